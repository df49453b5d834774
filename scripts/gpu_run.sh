#!/usr/bin/env bash
# The GPU run book: from a bare GPU machine (JAX with CUDA preinstalled, no registry), install the carried wheels,
# print the device, the versions and the commit, then run the project's GPU work in priority order as resumable
# stages (benchmarks/gpu_queue.py). Send the same command again to the warm machine and it continues where it
# stopped; every stage's records come back packed in $OUT/gpu_records.tar.gz.
#
#   bash scripts/wheelhouse.sh                          # here, once: the wheels into .whl (git-ignored)
#   POINTMAP_COMMIT=$(git rev-parse --short HEAD) bash scripts/gpu_run.sh [--budget-s 540] [--only STAGE ...]
#   bash scripts/gpu_run.sh --dry                       # any machine, the CPU included: the queue at tiny sizes
#
# Exit status: 0 when every stage it ran is done, 75 when work is left for the next call.
set -uo pipefail
cd "$(dirname "$0")/.."

if [ -x .venv/bin/python ]; then
  PY=.venv/bin/python  # a development checkout: the locked environment
else
  PY=python3
  SITE=/tmp/pointmap_site
  # the wheels once per machine: a second call to the same warm machine finds them installed
  if [ ! -f "$SITE/.installed" ]; then
    if ! ls .whl/*.whl >/dev/null 2>&1; then
      echo "gpu_run: no wheels in .whl/; run 'bash scripts/wheelhouse.sh' here and carry .whl" >&2
      exit 2
    fi
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$SITE" \
      .whl/*.whl || exit 2
    touch "$SITE/.installed"
  fi
  export PYTHONPATH="$SITE:$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
export PYTHONUNBUFFERED=1
# One compilation cache for every stage and call on this machine: a stage run again loads its programs.
export POINTMAP_CACHE=${POINTMAP_CACHE:-/tmp/pointmap_cache}

"$PY" - <<'EOF' || exit 2
import importlib.metadata as md, os, jax
print("gpu_run: device", jax.devices()[0].device_kind, "x", jax.device_count(), "| commit",
      os.environ.get("POINTMAP_COMMIT", "unknown"))
print("gpu_run:", ", ".join(f"{n} {md.version(n)}" for n in ("jax", "jaxlib", "flax", "optax", "orbax-checkpoint",
                                                             "mujoco", "mujoco-mjx", "numpy")))
EOF
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.used,memory.total,driver_version \
  --format=csv,noheader
exec "$PY" -m benchmarks.gpu_queue "$@"
