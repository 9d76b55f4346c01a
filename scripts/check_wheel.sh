#!/usr/bin/env bash
# The installed package works on its own: build the sdist and a wheel from it,
# install the wheel (not editable) into a fresh virtual environment, and from a temporary folder
# — no source tree, no PYTHONPATH — run `maacc-mj list` and a short bundled scenario.
#
#   scripts/check_wheel.sh            # PYTHON=python3.12 scripts/check_wheel.sh   KEEP=1 keeps the temp dir
#
# Dependencies come from the package index through pip (its cache is reused). Exit status 0 only
# when every check passed; each failure names itself.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY="${PYTHON:-python3}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/maacc-wheel.XXXXXX")"
trap '[ "${KEEP:-0}" = 1 ] && echo "kept $WORK" || rm -rf "$WORK"' EXIT
unset PYTHONPATH PYTHONHOME
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1
say() { echo "check_wheel: $*"; }
fail() { echo "check_wheel: FAILED: $*" >&2; exit 1; }

# 1. A clean copy of the source (symlinks kept as symlinks, no build leftovers or local runs).
say "copying the source tree"
mkdir -p "$WORK/src"
tar -C "$ROOT" -cf - --exclude=./.git --exclude=./.venv --exclude=./runs --exclude=./out \
    --exclude=./build --exclude=./dist --exclude='*.egg-info' --exclude=__pycache__ \
    --exclude=.pytest_cache --exclude=.mypy_cache --exclude=.ruff_cache \
    --exclude='maacc_mj/_kernels/*.so' --exclude='maacc_mj/_kernels/*.c' . | tar -C "$WORK/src" -xf -

# 2. Build: sdist, then the wheel from the sdist (what `python -m build` does), so the sdist is
#    proven complete too. Falls back to `pip wheel` when the `build` front-end cannot be installed.
say "building (python: $("$PY" -c 'import sys; print(sys.version.split()[0])'))"
"$PY" -m venv "$WORK/buildenv"
BPY="$WORK/buildenv/bin/python"
if "$BPY" -m pip install -q build >"$WORK/build-install.log" 2>&1; then
    "$BPY" -m build --outdir "$WORK/dist" "$WORK/src" >"$WORK/build.log" 2>&1 \
        || { cat "$WORK/build.log" >&2; fail "python -m build"; }
else
    say "(the build front-end is not installable here; using pip wheel)"
    "$BPY" -m pip wheel -q --no-deps -w "$WORK/dist" "$WORK/src" >"$WORK/build.log" 2>&1 \
        || { cat "$WORK/build.log" >&2; fail "pip wheel"; }
fi
if grep -i "SetuptoolsDeprecationWarning\|license.*deprecated" "$WORK/build.log" >/dev/null; then
    grep -i -A3 "deprecat" "$WORK/build.log" >&2; fail "the build warns about deprecated metadata"
fi
WHEEL="$(ls "$WORK"/dist/maacc_mj-*.whl 2>/dev/null | head -n1)"
[ -n "$WHEEL" ] || fail "no wheel in $WORK/dist"
say "built $(basename "$WHEEL")"

# 3. The archives hold the package data and the licence, and no symbolic links.
"$BPY" - "$WORK/dist" "$ROOT" <<'PYEOF' || fail "archive contents"
import sys, tarfile, zipfile
from pathlib import Path

dist = Path(sys.argv[1])
need = ["maacc_mj/assets/xml/scene.xml", "maacc_mj/assets/xml/agent.xml", "maacc_mj/assets/xml/target.xml",
        "maacc_mj/assets/scenarios/thesis_one_target_linear.toml", "maacc_mj/data/thesis_tables.json",
        "maacc_mj/assets/scenarios/harbour_otter_piers_tide.npz"]
whl = next(dist.glob("maacc_mj-*.whl"))
names = zipfile.ZipFile(whl).namelist()
missing = [n for n in need if n not in names]
meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
text = zipfile.ZipFile(whl).read(meta).decode()
lic = [n for n in names if n.endswith("/licenses/LICENSE") or n.endswith(".dist-info/LICENSE")]
errors = [f"wheel lacks {m}" for m in missing]
# every compiled kernel of the source tree is in the wheel, compiled (and its .pyi stub)
src = Path(sys.argv[2]) / "maacc_mj" / "_kernels"
for pyx in sorted(src.glob("*.pyx")):
    if not any(n.startswith(f"maacc_mj/_kernels/{pyx.stem}.") and n.endswith(".so") for n in names):
        errors.append(f"wheel lacks the compiled kernel maacc_mj/_kernels/{pyx.stem} (*.so)")
    if f"maacc_mj/_kernels/{pyx.stem}.pyi" not in names:
        errors.append(f"wheel lacks maacc_mj/_kernels/{pyx.stem}.pyi")
if "License-Expression: MIT" not in text:
    errors.append("wheel METADATA has no 'License-Expression: MIT'")
if not lic:
    errors.append("wheel has no LICENSE file")
for sd in dist.glob("maacc_mj-*.tar.gz"):
    with tarfile.open(sd) as tf:
        members = tf.getmembers()
        links = [m.name for m in members if m.issym() or m.islnk()]
        snames = {m.name.split("/", 1)[1] for m in members if "/" in m.name}
    errors += [f"sdist holds a link {n}" for n in links]
    errors += [f"sdist lacks {n}" for n in need + ["LICENSE"] if n not in snames]
for e in errors:
    print("  " + e, file=sys.stderr)
sys.exit(1 if errors else 0)
PYEOF
say "archives hold the MJCF pieces, bundled scenarios, thesis tables and LICENSE"

# 4. A fresh environment with only the wheel (and its dependencies).
say "installing into a fresh venv"
"$PY" -m venv "$WORK/venv"
VPY="$WORK/venv/bin/python"
"$VPY" -m pip install -q "$WHEEL" >"$WORK/install.log" 2>&1 || { cat "$WORK/install.log" >&2; fail "pip install"; }

# 5. From a folder that is not the source tree.
mkdir -p "$WORK/elsewhere"
cd "$WORK/elsewhere"
where="$("$VPY" -c 'import maacc_mj, pathlib; print(pathlib.Path(maacc_mj.__file__).parent)')"
case "$where" in "$WORK/venv/"*) ;; *) fail "maacc_mj imported from $where, not the venv";; esac
wv="$(basename "$WHEEL" | cut -d- -f2)"
cv="$("$WORK/venv/bin/maacc-mj" --version)"
[ "$cv" = "maacc-mj $wv" ] || fail "maacc-mj --version says '$cv', the wheel is $wv"
"$WORK/venv/bin/maacc-mj" list >"$WORK/list.txt" 2>&1 || { cat "$WORK/list.txt" >&2; fail "maacc-mj list"; }
for want in thesis_one_target_linear static_density cortes maacc_pi; do
    grep -q "$want" "$WORK/list.txt" || { cat "$WORK/list.txt" >&2; fail "maacc-mj list does not show $want"; }
done
grep -q "invalid" "$WORK/list.txt" && { cat "$WORK/list.txt" >&2; fail "a bundled scenario is invalid"; }
say "maacc-mj list shows the bundled scenarios and controllers"
"$VPY" - "$ROOT" <<'PYEOF' || fail "the compiled kernels"
import importlib, sys
from pathlib import Path
for pyx in sorted((Path(sys.argv[1]) / "maacc_mj" / "_kernels").glob("*.pyx")):
    mod = importlib.import_module(f"maacc_mj._kernels.{pyx.stem}")
    assert mod.__file__.endswith(".so"), mod.__file__
    print(f"check_wheel: kernel {pyx.stem} imports from the wheel ({Path(mod.__file__).name})")
PYEOF
"$WORK/venv/bin/maacc-mj" run thesis_one_target_linear --set sim.duration=5 --out OUT --no-figures --quiet \
    || fail "maacc-mj run thesis_one_target_linear"
"$VPY" - <<'PYEOF' || fail "OUT/summary.json"
import json, math
with open("OUT/summary.json") as fh:
    s = json.load(fh, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(f"non-JSON token {c}")))
assert s["duration"] == 5.0 and s["controller"] == "cortes", s
assert math.isfinite(s["team_energy"]) and s["team_energy"] > 0, s["team_energy"]
PYEOF
[ -f OUT/metrics.npz ] || fail "no OUT/metrics.npz"
say "OK: the wheel runs thesis_one_target_linear from $WORK/elsewhere"
