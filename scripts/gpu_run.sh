#!/usr/bin/env bash
# The GPU run book: from a bare GPU machine (JAX with CUDA preinstalled, no registry), install the carried wheels,
# print the device, the versions and the commit, then run the project's GPU work in priority order as resumable
# stages (benchmarks/gpu_queue.py). Send the same command again to the warm machine and it continues where it
# stopped; every stage's records come back packed in $OUT/gpu_records.tar.gz.
#
#   bash scripts/wheelhouse.sh                          # here, once: the wheels into .whl and .whl_big (git-ignored)
#   bash scripts/gpu_run.sh --stage-wheels              # carrying .whl_big: put the largest wheels on the machine, exit
#   POINTMAP_COMMIT=$(git rev-parse --short HEAD) bash scripts/gpu_run.sh [--budget-s 540] [--only STAGE ...]
#   bash scripts/gpu_run.sh --dry                       # any machine, the CPU included: the queue at tiny sizes
#   bash scripts/gpu_run.sh --stage-warp                # carrying .warp/partK: stage one part of warp-lang, exit
#
# The repository's tree and every wheel are more than one call carries: the wheels over 8 MiB are in .whl_big,
# staged on the machine's disk by a `--stage-wheels` call (carrying .whl_big) before the first queue call (carrying
# .whl); a call that carries both installs them at once. warp-lang (MuJoCo Warp, the `sim_renderers` stage) is too
# large for one call: `wheelhouse.sh` splits it into
# .warp/part0, part1, ...; send one `--stage-warp` call per part to the same warm machine (each carries that
# part alone), then the usual call carrying .whl joins the parts, checks the wheel's checksum and installs it.
#
# Exit status: 0 when every stage it ran is done, 75 when work is left for the next call.
set -uo pipefail
cd "$(dirname "$0")/.."

STAGE_ONLY=0
STAGE_WHEELS=0
args=()
for arg in "$@"; do
  case "$arg" in
    --stage-warp) STAGE_ONLY=1 ;;
    --stage-wheels) STAGE_WHEELS=1 ;;
    *) args+=("$arg") ;;
  esac
done
set -- "${args[@]+"${args[@]}"}"

SITE=/tmp/pointmap_site
WARP_STAGE=/tmp/pointmap_warp
WHEEL_STAGE=/tmp/pointmap_wheels
# Copies the carried wheels (.whl, .whl_big, whichever this call carries) to this machine's disk, where they wait
# for the call that has them all.
stage_wheels() {
  mkdir -p "$WHEEL_STAGE"
  for dir in .whl .whl_big; do
    if ls "$dir"/*.whl >/dev/null 2>&1; then cp "$dir"/*.whl "$WHEEL_STAGE"/; fi
  done
  if [ -f .whl/MANIFEST ]; then cp .whl/MANIFEST "$WHEEL_STAGE"/; fi
}
if [ "$STAGE_WHEELS" -eq 1 ]; then
  stage_wheels
  echo "gpu_run: $(ls "$WHEEL_STAGE"/*.whl 2>/dev/null | wc -l) wheels staged in $WHEEL_STAGE"
  exit 0
fi
# Copies the carried warp-lang parts to this machine's disk; once every part is there, joins, checks and installs
# the wheel into SITE. Prints how many parts it holds.
stage_warp() {
  for dir in .warp/part*/; do
    [ -f "$dir/WHEEL" ] || continue
    mkdir -p "$WARP_STAGE" && cp "$dir"/* "$WARP_STAGE"/
  done
  [ -f "$WARP_STAGE/WHEEL" ] || return 0
  local name parts sum have
  read -r name parts sum < "$WARP_STAGE/WHEEL"
  have=$(ls "$WARP_STAGE/$name".part* 2>/dev/null | wc -l)
  echo "gpu_run: warp-lang parts staged: $have of $parts"
  if [ "$have" -eq "$parts" ] && [ ! -f "$SITE/.warp_installed" ] && [ "$STAGE_ONLY" -eq 0 ]; then
    cat "$WARP_STAGE/$name".part* > "$WARP_STAGE/$name"
    if ! echo "$sum  $WARP_STAGE/$name" | sha256sum -c --quiet; then
      echo "gpu_run: the joined warp-lang wheel fails its checksum; re-stage its parts" >&2
      rm -f "$WARP_STAGE"/*
      return 0
    fi
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$SITE" "$WARP_STAGE/$name" \
      && touch "$SITE/.warp_installed" && echo "gpu_run: warp-lang installed"
  fi
}
if [ "$STAGE_ONLY" -eq 1 ]; then
  stage_warp
  exit 0
fi

if [ -x .venv/bin/python ]; then
  PY=.venv/bin/python  # a development checkout: the locked environment
else
  PY=python3
  # the wheels once per machine: a second call to the same warm machine finds them installed
  if [ ! -f "$SITE/.installed" ]; then
    stage_wheels
    if [ ! -f "$WHEEL_STAGE/MANIFEST" ]; then
      echo "gpu_run: no wheels in .whl/; run 'bash scripts/wheelhouse.sh' here and carry .whl" >&2
      exit 2
    fi
    missing=$(while read -r wheel; do [ -f "$WHEEL_STAGE/$wheel" ] || echo "$wheel"; done < "$WHEEL_STAGE/MANIFEST")
    if [ -n "$missing" ]; then
      echo "gpu_run: wheels missing: $(echo $missing | tr ' ' ',');" \
        "send 'bash scripts/gpu_run.sh --stage-wheels' carrying .whl_big first, or carry .whl and .whl_big" >&2
      exit 2
    fi
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$SITE" \
      "$WHEEL_STAGE"/*.whl || exit 2
    touch "$SITE/.installed"
  fi
  stage_warp
  export PYTHONPATH="$SITE:$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
export PYTHONUNBUFFERED=1
# The sender vouches for the commit: the copied tree may hold a stale .git that would name another commit (or
# "+dirty", and the records would be refused), so git is kept out of benchmarks/record.py's way
if [ -n "${POINTMAP_COMMIT:-}" ]; then export GIT_DIR=/nonexistent; fi
# One compilation cache for every stage and call on this machine: a stage run again loads its programs.
export POINTMAP_CACHE=${POINTMAP_CACHE:-/tmp/pointmap_cache}
# JAX takes 75% of the GPU's memory by default; the full-size pi0.5 + pointmap training step at batch 32 needs
# about 70 GB of the H100's 80 (the machine runs nothing else)
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.95}

"$PY" - <<'EOF' || exit 2
import importlib.metadata as md, os, jax
print("gpu_run: device", jax.devices()[0].device_kind, "x", jax.device_count(), "| commit",
      os.environ.get("POINTMAP_COMMIT", "unknown"))
def version(name):
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return "absent"
print("gpu_run:", ", ".join(f"{n} {version(n)}" for n in ("jax", "jaxlib", "flax", "optax", "orbax-checkpoint",
                                                         "mujoco", "mujoco-mjx", "warp-lang", "numpy")))
EOF
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.used,memory.total,driver_version \
  --format=csv,noheader
exec "$PY" -m benchmarks.gpu_queue "$@"
