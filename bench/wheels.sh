#!/usr/bin/env bash
# On a machine with network: download the wheels bench/gpu.sh needs on a GPU machine without one
# (everything snmap depends on except jax and jaxlib, which the GPU machine brings in its CUDA
# build). Usage: bench/wheels.sh [DIR] [PYTHON_VERSION] [PLATFORM]
#   e.g. bench/wheels.sh bench/wheels 3.11 manylinux2014_x86_64  -> copy DIR with the repository.
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-bench/wheels}
py=${2:-3.11}
plat=${3:-manylinux2014_x86_64}
mkdir -p "$dir"
# the pinned brax and flax, and the rest unpinned, as pyproject.toml lists them; --no-deps on the
# GPU side keeps its own jax
python3 -m pip download -q --dest "$dir" --only-binary=:all: --python-version "$py" --platform "$plat" \
    "brax==0.14.2" "flax<0.12.8" optax numpy matplotlib pillow tqdm scikit-fmm scikit-image \
    mujoco mujoco-mjx etils ml_collections absl-py orbax-checkpoint tensorstore chex toolz \
    msgpack rich typing_extensions pyyaml jaxopt trimesh tensorboardX scipy dm-tree \
    contourpy cycler fonttools kiwisolver packaging pyparsing python-dateutil six \
    imageio networkx lazy_loader tifffile glfw pyopengl
echo "wheels in $dir ($(ls "$dir" | wc -l) files)"
