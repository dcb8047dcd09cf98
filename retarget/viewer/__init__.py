"""The grasp viewer: a self-contained HTML page (WebGL, geometry embedded) of a hand, its object, contacts and
the human keypoints."""
from .html import scene_html, write_html
from .scene import Layer, Scene, grasp_scene

__all__ = ["Scene", "Layer", "grasp_scene", "scene_html", "write_html"]
