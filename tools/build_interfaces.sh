#!/usr/bin/env bash
# Builds the package's messages and services (msg/, srv/) with the real rosidl pipeline of
# CMakeLists.txt against the ROS 2 Jazzy wheel prefix in .venv, and installs the generated
# interfaces into that same prefix (the venv root), exactly where the wheels put their own
# message packages (-DORIGAMI_RC_INTERFACES_ONLY=ON: the Python package itself is the editable
# pip install of the source tree, which reaches these through its __path__):
#   .venv/lib/python3.11/site-packages/origami_rc_ros/{msg,srv,*.so}   generated Python modules
#   .venv/lib/liborigami_rc_ros__*.so                                  C/C++ typesupport libraries
#   .venv/share/origami_rc_ros/, .venv/include/origami_rc_ros/, ament index entries
# .venv/lib is on LD_LIBRARY_PATH in every venv python (the ros_wheels_bootstrapper .pth sets it
# and re-executes python), which rmw_fastrtps needs: it dlopens the typesupport libraries by bare
# name, so an rpath alone is not enough for a separate prefix.
#
# Called by tools/bootstrap.sh after the pip installs (and only when its inputs changed);
# can be run by hand: tools/build_interfaces.sh. Build tree: build/interfaces (wiped each run).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
PKG=origami_rc_ros
SRC="$ROOT"
BUILD="$ROOT/build/interfaces"
MANIFEST="$VENV/.$PKG-install-manifest.txt"

[[ -x "$PY" ]] || { echo "build_interfaces: $PY missing; run tools/bootstrap.sh" >&2; exit 1; }
command -v cmake >/dev/null 2>&1 || { echo "build_interfaces: cmake is required (apt-get install cmake g++)" >&2; exit 1; }

# 1. The wheels' exported CMake files name include directories of the machine the wheels were
#    built on (/opt/python/cp311-cp311/...). Point them at this interpreter's Python headers and
#    numpy's headers. Idempotent: only entries that do not exist are rewritten.
"$PY" - "$VENV" <<'EOF'
import glob, os, re, sys, sysconfig
import numpy
venv = sys.argv[1]
py_inc, np_inc = sysconfig.get_paths()['include'], numpy.get_include()
for path in (py_inc, np_inc):
    if not os.path.isdir(path):
        sys.exit(f'build_interfaces: include directory {path} does not exist')
changed = 0
for f in sorted(glob.glob(os.path.join(venv, 'share', '*', 'cmake', '*__rosidl_generator_pyExport.cmake'))):
    text = open(f).read()
    def fix(m):
        dirs = []
        for d in m.group(2).split(';'):
            if d and not d.startswith('$') and not os.path.isdir(d):
                if re.search(r'/numpy/(_core/|core/)?include$', d):
                    d = np_inc
                elif re.search(r'/include/python3\.\d+$', d):
                    d = py_inc
            dirs.append(d)
        return m.group(1) + ';'.join(dirs) + m.group(3)
    new = re.sub(r'(INTERFACE_INCLUDE_DIRECTORIES ")([^"]*)(")', fix, text)
    if new != text:
        with open(f, 'w') as fh:
            fh.write(new)
        changed += 1
print(f'build_interfaces: rewrote build-machine include paths in {changed} exported CMake file(s)')
EOF

# 2. Remove a previous install (files of the last install manifest, then the package's own dirs),
#    so a deleted .msg leaves nothing behind.
if [[ -f "$MANIFEST" ]]; then
  while IFS= read -r f; do
    [[ "$f" == "$VENV"/* ]] && rm -f -- "$f"
  done < "$MANIFEST"
fi
rm -rf "$VENV/share/$PKG" "$VENV/include/$PKG" "$VENV"/lib/python3.*/site-packages/"$PKG" \
       "$VENV"/lib/python3.*/site-packages/"$PKG"-*.egg-info
# the separate message package of releases before 0.2.0 (origami_rc_interfaces)
OLD=origami_rc_interfaces
if [[ -f "$VENV/.$OLD-install-manifest.txt" ]]; then
  while IFS= read -r f; do
    [[ "$f" == "$VENV"/* ]] && rm -f -- "$f"
  done < "$VENV/.$OLD-install-manifest.txt"
  rm -f "$VENV/.$OLD-install-manifest.txt"
fi
rm -rf "$VENV/share/$OLD" "$VENV/include/$OLD" "$VENV"/lib/python3.*/site-packages/"$OLD" \
       "$VENV"/lib/python3.*/site-packages/"$OLD"-*.egg-info

# 3. Configure, build, install. AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH = the wheel prefix.
rm -rf "$BUILD"
mkdir -p "$BUILD"
export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
export PATH="$VENV/bin:$PATH"
log="$BUILD/build.log"
echo "build_interfaces: building $PKG (log: ${log#"$ROOT"/})"
if ! {
  cmake -S "$SRC" -B "$BUILD" \
    -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_INSTALL_PREFIX="$VENV" \
    -DPython3_EXECUTABLE="$PY" \
    -DBUILD_TESTING=OFF \
    -DORIGAMI_RC_INTERFACES_ONLY=ON &&
  cmake --build "$BUILD" --parallel "$(nproc 2>/dev/null || echo 2)" &&
  cmake --install "$BUILD"
} >"$log" 2>&1; then
  tail -n 40 "$log" >&2
  echo "build_interfaces: FAILED building $PKG; full log in $log" >&2
  exit 1
fi
cp "$BUILD/install_manifest.txt" "$MANIFEST"

# 4. Check from a clean environment, outside the source tree, that the generated types import
#    through the editable package and have C typesupport.
(cd / && env -i HOME="${HOME:-/tmp}" "$PY" -c "
from $PKG.msg import ReadoutOutput
from rclpy.serialization import serialize_message, deserialize_message
m = ReadoutOutput(step=1, output=[0.5])
assert deserialize_message(serialize_message(m), ReadoutOutput) == m
") || { echo "build_interfaces: the installed $PKG does not import or serialize" >&2; exit 1; }
echo "build_interfaces: $PKG installed into .venv"
