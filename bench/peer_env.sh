#!/usr/bin/env bash
# The peer (dex-retargeting 0.5.0) in its own venv, only for benchmarks; it is not a dependency of retarget.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [ ! -x .venv-peer/bin/python ] || ! .venv-peer/bin/python -c "import dex_retargeting" 2>/dev/null; then
  python3.11 -m venv .venv-peer
  .venv-peer/bin/pip install -q dex-retargeting==0.5.0 torch==2.13.0 six
fi
echo "$(pwd)/.venv-peer/bin/python"
