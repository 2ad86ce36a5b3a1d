#!/usr/bin/env bash
# Check that fusion works as an installed package: build its wheel, check that it holds the
# committed learned models, install it (not editable, not from this checkout) into a fresh
# virtual environment, and run `fusion register --coarse deepgmr` from another folder on a
# small generated pair; the registration must load the models from the installed package.
#
#   bash scripts/check_wheel.sh [WORK_DIR]      (default: a new temporary folder)
#
# pip's cache (and the local wheel mirrors of setup.sh) make the dependencies quick; torch is
# pinned to its CPU build as in scripts/setup.sh.
set -euo pipefail
unset PYTHONPATH  # nothing may come from the checkout
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(realpath "${1:-$(mktemp -d)}")"
python="${PYTHON:-$repo/.venv/bin/python}"
mkdir -p "$work/dist" "$work/elsewhere"
t0=$SECONDS

"$python" -m pip wheel -q --no-deps --no-build-isolation -w "$work/dist" "$repo" \
  2> "$work/build.log" || { cat "$work/build.log" >&2; exit 1; }
wheel="$(ls "$work"/dist/fusion-*.whl)"
echo "built $(basename "$wheel") ($(du -k "$wheel" | cut -f1) KiB) in $((SECONDS - t0)) s"
listing="$("$python" -m zipfile -l "$wheel")"
for model in deepgmr rpmnet; do
  grep -q "fusion/registration/learned/weights/$model.pt" <<< "$listing" \
    || { echo "FAIL: the wheel holds no $model.pt" >&2; exit 1; }
done
echo "the wheel holds deepgmr.pt and rpmnet.pt"

t1=$SECONDS
"$python" -m venv "$work/venv"
venv_py="$work/venv/bin/python"
"$venv_py" -m pip install -q "torch==2.13.0"
"$venv_py" -m pip install -q "$wheel[learned]"
echo "installed into a fresh venv in $((SECONDS - t1)) s"

cd "$work/elsewhere"
installed="$("$venv_py" -c 'import fusion, os; print(os.path.dirname(fusion.__file__))')"
case "$installed" in
  "$work/venv/"*) echo "fusion imported from $installed" ;;
  *) echo "FAIL: fusion imported from $installed, not from the fresh venv" >&2; exit 1 ;;
esac

"$venv_py" - <<'PY'
# A small pair: a room open on one side (so no turn maps it onto itself) with a block in one
# corner (target, metres), and the same surfaces resampled, turned by 40° about z, scaled by
# 0.5 and moved (source).
import numpy as np
from fusion.io import write_cloud
from fusion.types import Cloud, Sim3

rng = np.random.default_rng(0)


def room(n: int) -> np.ndarray:
    side = rng.integers(0, 6, n)
    u, v, h = rng.uniform(0, 1, n), rng.uniform(0, 1, n), rng.uniform(0, 2.5, n)
    walls = {0: (0 * u, 4 * v, h), 1: (6 * u, 0 * v, h), 2: (6 * u, 0 * v + 4, h)}
    xyz = np.c_[6 * u, 4 * v, 0 * h]  # side 3: the floor
    for k, (x, y, z) in walls.items():
        xyz[side == k] = np.c_[x, y, z][side == k]
    block = side >= 4  # a 1.5 x 1 x 1.2 m block against the wall x = 0, y = 0
    xyz[block] = np.c_[1.5 * u, 1.0 + 0 * v, 1.2 * v][block]
    top = block & (side == 5)
    xyz[top] = np.c_[1.5 * u, 1.0 * v, 1.2 + 0 * v][top]
    return xyz


T_source_target = Sim3.from_yaw(np.radians(40.0)) @ Sim3(0.5, np.eye(3), [1.0, -2.0, 0.3])
write_cloud("target.ply", Cloud(xyz=room(6000)))
write_cloud("source.ply", Cloud(xyz=T_source_target.apply(room(5000))))
PY

t2=$SECONDS
"$work/venv/bin/fusion" -q register source.ply target.ply --coarse deepgmr --out reg
echo "fusion register --coarse deepgmr ran in $((SECONDS - t2)) s"
"$venv_py" - "$installed" <<'PY'
# The registration's report names the checkpoint each learned step loaded.
import json
import re
import sys
from pathlib import Path

installed = Path(sys.argv[1])
text = Path("reg/registration.json").read_text()
loaded = sorted(set(re.findall(r'"([^"]*deepgmr\.pt)"', text)))
print("deepgmr weights loaded from:", *loaded)
if not loaded or not all(Path(p).is_relative_to(installed) for p in loaded):
    sys.exit("FAIL: the weights did not come from the installed package")
T = json.loads(text)["T_target_source"]
print(f"scale {T['scale']:.5f} (true 2), rotation {json.loads(text)['rotation_deg']:.3f}° (true 40)")
if abs(T["scale"] - 2.0) > 0.02:
    sys.exit("FAIL: the registration did not recover the scale")
PY
echo "OK in $((SECONDS - t0)) s: the installed wheel registers with its committed deepgmr model"
