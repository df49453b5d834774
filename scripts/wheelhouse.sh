#!/usr/bin/env bash
# Downloads the wheels an offline GPU machine needs to run pointmap_jax when it already has JAX (with CUDA),
# NumPy, SciPy and Pillow installed but no package registry: flax, optax, orbax, MuJoCo + MJX, TFDS and their
# pure dependencies, at the versions of requirements.lock, for CPython 3.12 on x86-64 Linux.
#
#   bash scripts/wheelhouse.sh [DIR]          # default DIR: .whl, and DIR_big for the largest (both git-ignored)
#   # on the offline machine, from the repo root:
#   python3 -m pip install --no-index --no-deps --target /tmp/site DIR/*.whl DIR_big/*.whl
#   export PYTHONPATH=/tmp/site:$PWD
#
# It also writes warp-lang's wheel (MuJoCo Warp's kernels, renderer="mjwarp"; 149 MB, more than one device call
# carries) as parts of at most 48 MiB in .warp/part0, .warp/part1, ... (git-ignored), each with the whole
# wheel's checksum: carry one part per call to a warm machine (`scripts/gpu_run.sh --stage-warp`), and the call
# that finds every part joins and installs it.
#
# JAX, NumPy and the CUDA plugins are left out on purpose: the machine's own builds match its driver. MJX's
# bundled test models (6.5 MB of meshes) are stripped from its wheel; nothing imports them.
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${1:-.whl}
mkdir -p "$DIR"
PACKAGES=(
  absl-py aiofiles array-record attrs cloudpickle dm-tree docstring-parser einops etils flax fsspec
  googleapis-common-protos grain humanize immutabledict importlib-resources markdown-it-py mdurl msgpack
  mujoco mujoco-core mujoco-mjx optax orbax-checkpoint portpicker prometheus-client protobuf psutil pygments
  pyyaml rich shtab simple-parsing simplejson six tensorflow-datasets tensorflow-metadata tensorstore termcolor
  toml tqdm treescope trimesh typeguard typing-extensions tyro wrapt zipp
)
PLATFORMS=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64
           --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64)
for name in "${PACKAGES[@]}"; do
  pin=$(grep -i "^${name}==" requirements.lock || true)
  if [ -z "$pin" ]; then
    echo "wheelhouse: $name is not in requirements.lock" >&2
    exit 1
  fi
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: --python-version 3.12 \
    --implementation cp "${PLATFORMS[@]}" -d "$DIR" "$pin"
done
# promise (a TFDS dependency) is published as a source distribution only: build its pure-Python wheel
pin=$(grep -i "^promise==" requirements.lock)
python3 -m pip wheel --quiet --disable-pip-version-check --no-deps -w "$DIR" "$pin"
for wheel in "$DIR"/mujoco_mjx-*.whl; do
  zip -q -d "$wheel" 'mujoco/mjx/test_data/*' || true
done
# The wheels over 8 MiB (tensorstore, mujoco-core) go to DIR_big: with the repository's tree, all of them
# together are more than one device call carries. MANIFEST (in DIR) names every wheel, so the machine can tell
# which are still missing.
BIG="${DIR%/}_big"
rm -rf "$BIG" && mkdir -p "$BIG"
(cd "$DIR" && ls ./*.whl | sed 's|^\./||') > "$DIR/MANIFEST"
find "$DIR" -maxdepth 1 -name '*.whl' -size +8M -exec mv {} "$BIG"/ \;
du -sh "$DIR" "$BIG"

WARP=.warp
pin=$(grep -i "^warp-lang==" requirements.lock)
rm -rf "$WARP" && mkdir -p "$WARP/whole"
python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: --python-version 3.12 \
  --implementation cp "${PLATFORMS[@]}" -d "$WARP/whole" "$pin"
wheel=$(ls "$WARP"/whole/warp_lang-*.whl)
name=$(basename "$wheel")
split -b 48M -d -a 2 "$wheel" "$WARP/whole/$name.part"
parts=$(ls "$WARP"/whole/"$name".part* | wc -l)
sum=$(sha256sum "$wheel" | cut -d' ' -f1)
i=0
for part in "$WARP"/whole/"$name".part*; do
  mkdir -p "$WARP/part$i"
  mv "$part" "$WARP/part$i/"
  printf '%s %s %s\n' "$name" "$parts" "$sum" > "$WARP/part$i/WHEEL"
  i=$((i + 1))
done
rm -rf "$WARP/whole"
du -sh "$WARP"/part*
