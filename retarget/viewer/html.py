"""A self-contained HTML page that draws a :class:`Scene` with WebGL: no network, no library, the geometry
embedded as JSON. Drag to rotate, wheel to zoom, shift-drag to pan, double-click to reset; the legend toggles
layers. The page sets ``document.body.dataset.drawn`` and logs one console line once the scene is drawn."""
from __future__ import annotations

import json
from pathlib import Path

from hands.fileio import write_text

from .scene import Scene

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
html,body{margin:0;height:100%;background:#fafafa;font:13px sans-serif;overflow:hidden}
canvas{display:block;width:100vw;height:100vh}
#legend{position:absolute;top:8px;left:8px;background:rgba(255,255,255,.85);padding:6px 10px;border-radius:4px}
#legend label{display:block;cursor:pointer}
#legend span{display:inline-block;width:10px;height:10px;margin:0 6px 0 4px}
#help{position:absolute;bottom:6px;left:8px;color:#666}
</style></head><body>
<canvas id="c"></canvas><div id="legend"><b>__TITLE__</b></div>
<div id="help">drag: rotate &middot; wheel: zoom &middot; shift-drag: pan &middot; double-click: reset</div>
<script id="scene" type="application/json">__DATA__</script>
<script>
"use strict";
(function () {
  const scene = JSON.parse(document.getElementById("scene").textContent);
  const canvas = document.getElementById("c");
  const gl = canvas.getContext("webgl", {antialias: true, preserveDrawingBuffer: true});
  if (!gl) { document.body.insertAdjacentHTML("beforeend", "<p>WebGL is not available in this browser.</p>");
             console.error("retarget viewer: WebGL unavailable"); return; }
  const vs = `attribute vec3 p; attribute vec3 n; uniform mat4 M; uniform mat4 V; uniform float ps;
    varying vec3 vn; void main(){ vn = (V * vec4(n, 0.0)).xyz; gl_Position = M * vec4(p, 1.0); gl_PointSize = ps; }`;
  const fs = `precision mediump float; varying vec3 vn; uniform vec3 col; uniform float lit;
    void main(){ float l = lit > 0.5 ? 0.35 + 0.65 * abs(normalize(vn).z) : 1.0; gl_FragColor = vec4(col * l, 1.0); }`;
  function shader(type, src) { const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s)); return s; }
  const prog = gl.createProgram();
  gl.attachShader(prog, shader(gl.VERTEX_SHADER, vs)); gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, fs));
  gl.linkProgram(prog); gl.useProgram(prog);
  const loc = {p: gl.getAttribLocation(prog, "p"), n: gl.getAttribLocation(prog, "n"), M: gl.getUniformLocation(prog, "M"),
    V: gl.getUniformLocation(prog, "V"), ps: gl.getUniformLocation(prog, "ps"), col: gl.getUniformLocation(prog, "col"),
    lit: gl.getUniformLocation(prog, "lit")};
  let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  const layers = scene.layers.map(function (L) {
    const v = L.v, f = L.f || [];
    for (let i = 0; i < v.length; i += 3) for (let k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], v[i + k]); hi[k] = Math.max(hi[k], v[i + k]); }
    let pos, nor, mode, count;
    if (L.kind === "mesh") {  // flat shading: one normal per face, three vertices per face
      pos = new Float32Array(f.length * 3); nor = new Float32Array(f.length * 3);
      for (let t = 0; t < f.length; t += 3) {
        const a = 3 * f[t], b = 3 * f[t + 1], c = 3 * f[t + 2];
        const u = [v[b] - v[a], v[b + 1] - v[a + 1], v[b + 2] - v[a + 2]], w = [v[c] - v[a], v[c + 1] - v[a + 1], v[c + 2] - v[a + 2]];
        const nx = u[1] * w[2] - u[2] * w[1], ny = u[2] * w[0] - u[0] * w[2], nz = u[0] * w[1] - u[1] * w[0];
        const s = Math.hypot(nx, ny, nz) || 1;
        [a, b, c].forEach(function (j, r) { pos.set([v[j], v[j + 1], v[j + 2]], 3 * (t + r)); nor.set([nx / s, ny / s, nz / s], 3 * (t + r)); });
      }
      mode = gl.TRIANGLES; count = f.length;
    } else if (L.kind === "lines") {
      pos = new Float32Array(f.length * 3);
      f.forEach(function (j, r) { pos.set([v[3 * j], v[3 * j + 1], v[3 * j + 2]], 3 * r); });
      nor = new Float32Array(pos.length); mode = gl.LINES; count = f.length;
    } else { pos = new Float32Array(v); nor = new Float32Array(v.length); mode = gl.POINTS; count = v.length / 3; }
    const bp = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, bp); gl.bufferData(gl.ARRAY_BUFFER, pos, gl.STATIC_DRAW);
    const bn = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, bn); gl.bufferData(gl.ARRAY_BUFFER, nor, gl.STATIC_DRAW);
    return {name: L.name, kind: L.kind, rgb: L.rgb, bp: bp, bn: bn, mode: mode, count: count, on: true};
  });
  const center = [0, 1, 2].map(function (k) { return (lo[k] + hi[k]) / 2; });
  const radius = Math.max(1e-3, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
  const up = scene.up || [0, 0, 1];
  let yaw, pitch, dist, pan;
  function reset() { yaw = 0.6; pitch = 0.35; dist = 2.6 * radius; pan = [0, 0]; }
  reset();
  function norm(a) { const s = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / s, a[1] / s, a[2] / s]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  const z0 = norm(up), x0 = norm(cross(Math.abs(z0[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0], z0)), y0 = cross(z0, x0);
  function draw() {
    const W = canvas.clientWidth, H = canvas.clientHeight;
    if (canvas.width !== W || canvas.height !== H) { canvas.width = W; canvas.height = H; }
    gl.viewport(0, 0, W, H); gl.clearColor(0.98, 0.98, 0.98, 1); gl.enable(gl.DEPTH_TEST);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const dir = [0, 1, 2].map(function (k) { return cp * (cy * x0[k] + sy * y0[k]) + sp * z0[k]; });  // target -> eye
    const zc = norm(dir), xc = norm(cross(z0, zc)), yc = cross(zc, xc);
    const tgt = [0, 1, 2].map(function (k) { return center[k] + pan[0] * xc[k] + pan[1] * yc[k]; });
    const eye = [0, 1, 2].map(function (k) { return tgt[k] + dist * zc[k]; });
    const V = [xc[0], yc[0], zc[0], 0, xc[1], yc[1], zc[1], 0, xc[2], yc[2], zc[2], 0,
               -dot(xc, eye), -dot(yc, eye), -dot(zc, eye), 1];
    const near = Math.max(dist - 2 * radius, dist * 0.01), far = dist + 2 * radius, f = 1 / Math.tan(0.5 * 0.7), a = W / H;
    const P = [f / a, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1, 0, 0, 2 * far * near / (near - far), 0];
    const M = new Float32Array(16);
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) { let s = 0; for (let k = 0; k < 4; k++) s += P[k * 4 + j] * V[i * 4 + k]; M[i * 4 + j] = s; }
    gl.uniformMatrix4fv(loc.M, false, M); gl.uniformMatrix4fv(loc.V, false, new Float32Array(V));
    let tris = 0;
    layers.forEach(function (L) {
      if (!L.on) return;
      gl.bindBuffer(gl.ARRAY_BUFFER, L.bp); gl.enableVertexAttribArray(loc.p); gl.vertexAttribPointer(loc.p, 3, gl.FLOAT, false, 0, 0);
      gl.bindBuffer(gl.ARRAY_BUFFER, L.bn); gl.enableVertexAttribArray(loc.n); gl.vertexAttribPointer(loc.n, 3, gl.FLOAT, false, 0, 0);
      gl.uniform3fv(loc.col, L.rgb); gl.uniform1f(loc.lit, L.kind === "mesh" ? 1 : 0);
      gl.uniform1f(loc.ps, L.kind === "points" ? (L.name === "contacts" ? 9 : 7) : 1);
      gl.drawArrays(L.mode, 0, L.count); if (L.kind === "mesh") tris += L.count / 3;
    });
    if (!document.body.dataset.drawn) { document.body.dataset.drawn = String(tris);
      console.log("retarget viewer: drawn " + layers.length + " layers, " + tris + " triangles"); }
  }
  const legend = document.getElementById("legend");
  layers.forEach(function (L) {
    const lab = document.createElement("label"), box = document.createElement("input"), sw = document.createElement("span");
    box.type = "checkbox"; box.checked = true; box.onchange = function () { L.on = box.checked; draw(); };
    sw.style.background = "rgb(" + L.rgb.map(function (c) { return Math.round(255 * c); }).join(",") + ")";
    lab.appendChild(box); lab.appendChild(sw); lab.appendChild(document.createTextNode(L.name)); legend.appendChild(lab);
  });
  let drag = null;
  canvas.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY, e.shiftKey]; });
  window.addEventListener("mouseup", function () { drag = null; });
  window.addEventListener("mousemove", function (e) {
    if (!drag) return; const dx = e.clientX - drag[0], dy = e.clientY - drag[1]; drag[0] = e.clientX; drag[1] = e.clientY;
    if (drag[2]) { const s = dist / canvas.clientHeight; pan[0] -= dx * s; pan[1] += dy * s; }
    else { yaw -= dx * 0.01; pitch = Math.max(-1.55, Math.min(1.55, pitch + dy * 0.01)); }
    draw(); });
  canvas.addEventListener("wheel", function (e) { e.preventDefault(); dist *= Math.exp(e.deltaY * 0.001); draw(); }, {passive: false});
  canvas.addEventListener("dblclick", function () { reset(); draw(); });
  window.addEventListener("resize", draw);
  draw();
})();
</script></body></html>
"""


def scene_html(scene: Scene, up=None) -> str:
    """The page's text. ``up``: the world direction drawn upwards (default z; a camera frame's −gravity)."""
    data = scene.to_json()
    if up is not None:
        data["up"] = [float(v) for v in up]
    # "</" inside a script element would end it: JSON allows the escaped form
    text = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    title = scene.title.replace("&", "&amp;").replace("<", "&lt;")
    return _PAGE.replace("__TITLE__", title).replace("__DATA__", text)


def write_html(scene: Scene, path, up=None) -> Path:
    """Write the page (atomically: a partial page is never left behind)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, scene_html(scene, up))
