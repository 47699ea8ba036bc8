#!/usr/bin/env bash
# Set up the workspace from nothing, or bring it up to date: a project-local venv with the pinned
# dependencies (one resolver pass), then a colcon build of every package in src/.
#
# Idempotent and quick: the venv is reinstalled only when requirements.txt or the Python changes,
# and colcon runs only for packages whose sources changed (plus the packages that depend on them).
# Environment knobs: PYTHON (interpreter for the venv, default python3.11 or python3),
# SPSP_VENV (venv path, default .venv in the repository).
# `tools/bootstrap.sh bench` also installs the bench-only extras of requirements-bench.txt.
# `tools/bootstrap.sh venv` makes (or repairs) the venv alone, without installing anything.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${SPSP_VENV:-$ROOT/.venv}"
STAMPS="$ROOT/build/.spsp-stamps"
started_ms=$(($(date +%s%N) / 1000000))

log() { printf 'bootstrap: %s\n' "$*" >&2; }

pick_python() {
  if [[ -n "${PYTHON:-}" ]]; then echo "$PYTHON"; return; fi
  for candidate in python3.11 python3; do
    if command -v "$candidate" >/dev/null 2>&1; then echo "$candidate"; return; fi
  done
  log "no python3 found; install Python 3.11 or set PYTHON"; exit 1
}

# --- 1. venv with pinned dependencies --------------------------------------------------------
python_bin="$(pick_python)"
if ! "$python_bin" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  log "the ros-jazzy-* wheels are built for CPython 3.11; $python_bin is $("$python_bin" -V 2>&1)"
  exit 1
fi
if [[ ! -x "$VENV/bin/python" ]]; then
  log "creating venv at $VENV"
  "$python_bin" -m venv "$VENV"
elif ! compgen -G "$VENV/lib/python3*/site-packages/pip/__init__.py" >/dev/null; then
  # `python -m venv` writes bin/python before it installs pip: a set-up stopped in between
  # (Ctrl-C) leaves a venv that cannot install anything
  log "the venv at $VENV has no pip (a set-up stopped early?): creating it again"
  "$python_bin" -m venv --clear "$VENV"
fi
[[ "${1:-}" == "venv" ]] && exit 0
install_pinned() {  # $1: requirements file, $2: stamp name; true when it (re)installed
  local hash stamp="$VENV/.spsp-$2" pip_log="$VENV/.spsp-$2.log"
  hash="$( { "$VENV/bin/python" -V; cat "$1"; } | sha256sum | cut -d' ' -f1)"
  [[ "$(cat "$stamp" 2>/dev/null)" == "$hash" ]] && return 1
  log "installing pinned dependencies of $1 (changed, or new venv)"
  if ! "$VENV/bin/python" -m pip install --disable-pip-version-check -r "$1" \
      >"$pip_log" 2>&1; then
    tail -n 40 "$pip_log" >&2; log "pip install failed; full log in $pip_log"; exit 1
  fi
  echo "$hash" > "$stamp"
}
if install_pinned requirements.txt requirements; then
  rm -rf "$STAMPS"  # a new toolchain invalidates every build
fi
if [[ "${1:-}" == "bench" ]]; then
  install_pinned requirements-bench.txt requirements-bench || true
fi

# --- 2. colcon build of changed packages -----------------------------------------------------
export VIRTUAL_ENV="$VENV"
export PATH="$VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"

package_hash() {  # content hash of one package's sources and of the shared build inputs
  {
    find "src/$1" -type f ! -path '*/__pycache__/*' ! -name '*.pyc' -print0 | sort -z \
      | xargs -0 sha256sum
    sha256sum colcon.meta cmake/strip_build_host_includes.cmake
  } | sha256sum | cut -d' ' -f1
}

mkdir -p "$STAMPS"
changed=()
declare -A hashes
for dir in src/*/; do
  pkg="$(basename "$dir")"
  [[ -f "$dir/package.xml" ]] || continue
  hashes[$pkg]="$(package_hash "$pkg")"
  if [[ "$(cat "$STAMPS/$pkg" 2>/dev/null)" != "${hashes[$pkg]}" \
        || ! -d "install/$pkg" ]]; then
    changed+=("$pkg")
  fi
done

if ((${#changed[@]})); then
  log "colcon build: ${changed[*]} (and what depends on them)"
  colcon build --symlink-install --event-handlers console_cohesion- summary+ \
    --packages-above "${changed[@]}" \
    --cmake-args "-DCMAKE_PROJECT_INCLUDE=$ROOT/cmake/strip_build_host_includes.cmake" >&2
  for pkg in "${!hashes[@]}"; do echo "${hashes[$pkg]}" > "$STAMPS/$pkg"; done
fi

# --- 3. native libraries, built for this machine ---------------------------------------------
# The Hungarian solver and the fused kernels (C through ctypes), compiled now rather than inside
# a policy node's first tick (spsp_policy/prebuild.py). Skipped while their sources, this CPU,
# the compiler and the cache location are the same and the built files are still there.
native_stamp="$STAMPS/native"
native_key="$( {
  sha256sum src/spsp_sim/spsp_sim/{native.py,assignment.py,_assignment.c} \
    src/spsp_policy/spsp_policy/{fused.py,_fused.c,prebuild.py}
  grep -m1 -E '^(flags|Features)' /proc/cpuinfo || uname -m
  printf '%s|' "${CC:-}" "$(command -v cc || true)" "${SPSP_CACHE_DIR:-}" \
    "${XDG_CACHE_HOME:-}" "$HOME"
} | sha256sum | cut -d' ' -f1)"
native_current() {
  [[ "$(head -n1 "$native_stamp" 2>/dev/null)" == "$native_key" ]] || return 1
  local lib
  while read -r lib; do [[ -f "$lib" ]] || return 1; done < <(tail -n +2 "$native_stamp")
}
if ! native_current; then
  log "building native libraries for this machine"
  if libs="$( (set +u; . install/setup.sh; "$VENV/bin/python" -m spsp_policy.prebuild) )"; then
    { echo "$native_key"; [[ -z "$libs" ]] || echo "$libs"; } > "$native_stamp"
  else
    log "native libraries: prebuild failed (first use builds them, or falls back to PyTorch)"
  fi
fi

# --- 4. the `ros2` command (tools/ros2lite) ---------------------------------------------------
# $VENV/bin/ros2 runs `python -m ros2lite`, which hands over to a real ros2cli when one is
# installed. Written atomically, and only when its text changes. It takes ros2lite from the
# workspace env.sh activated (SPSP_ROOT), else the one holding the venv, else the last one that
# bootstrapped it: a venv shared by checkouts (SPSP_VENV) follows the active checkout.
launcher="$VENV/bin/ros2"
launcher_tmp="$(mktemp "$VENV/bin/.ros2.XXXXXX")"
{
  printf '#!/usr/bin/env bash\n'
  printf '# ros2lite-launcher: written by tools/bootstrap.sh; see tools/ros2lite/ros2lite.\n'
  printf 'venv_python=%q\nvenv_parent=%q\nbootstrapped=%q\n' \
    "$VENV/bin/python" "$(dirname "$VENV")" "$ROOT"
  cat <<'EOF'
for root in "${SPSP_ROOT:-}" "$venv_parent" "$bootstrapped"; do
  [[ -n "$root" && -d "$root/tools/ros2lite/ros2lite" ]] && break
done
export ROS2LITE_LAUNCHER="${BASH_SOURCE[0]}"
export PYTHONPATH="$root/tools/ros2lite${PYTHONPATH:+:$PYTHONPATH}"
exec "$venv_python" -m ros2lite "$@"
EOF
} > "$launcher_tmp"
chmod 755 "$launcher_tmp"
if cmp -s "$launcher_tmp" "$launcher"; then rm -f "$launcher_tmp"; else
  mv -f "$launcher_tmp" "$launcher"; log "wrote $launcher"
fi

elapsed_ms=$(($(date +%s%N) / 1000000 - started_ms))
log "ready in $((elapsed_ms / 1000)).$(printf '%03d' $((elapsed_ms % 1000))) s"
