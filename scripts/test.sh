#!/usr/bin/env bash
# The README's test command: on a fresh Debian/Ubuntu machine with Rust (rustup), installs the
# system packages the tests need when they are missing, then runs the whole test suite.
#
#   mesa-vulkan-drivers libvulkan1  the wgpu tests on Mesa's software Vulkan (lavapipe)
#   chromium                        the viewer test (crates/seg3d-viewer/tests/viewer_browser.rs)
#   slurm-wlm munge                 the Slurm test (tests/cli_slurm.rs): a one-node cluster on the
#                                   loopback, started by tests/slurm/cluster.sh as root
#   python3 python3-venv            the server's client test (tests/cli_serve.rs) runs Triton's
#                                   client, tritonclient[http] from PyPI, in a venv outside the
#                                   clone: $SEG3D_CLIENT_VENV, by default ~/.cache/seg3d-client-venv
#
# Installing needs root (or sudo); without either it names the command to run and stops.
# Extra arguments go to `cargo test` (e.g. `scripts/test.sh --test sizes`).
set -euo pipefail
cd "$(dirname "$0")/.."

command -v cargo >/dev/null || {
  echo "scripts/test.sh: cargo not found: install Rust 1.95 with rustup (https://rustup.rs), then run this again" >&2
  exit 1
}

need=()
if command -v dpkg >/dev/null; then
  for pkg in mesa-vulkan-drivers libvulkan1; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
  done
fi
# Any Chromium or Chrome on PATH (or named by SEG3D_CHROMIUM) serves the viewer test.
if [ -z "${SEG3D_CHROMIUM:-}" ] && ! command -v chromium chromium-browser google-chrome google-chrome-stable >/dev/null; then
  need+=(chromium)
fi
# The Slurm test starts its own one-node cluster (tests/slurm/cluster.sh).
for b in slurmctld slurmd sbatch; do
  command -v "$b" >/dev/null || { need+=(slurm-wlm); break; }
done
command -v munged >/dev/null || need+=(munge)

# The client venv needs Python's venv module (Debian splits it into python3-venv).
client_venv="${SEG3D_CLIENT_VENV:-$HOME/.cache/seg3d-client-venv}"
if [ ! -x "$client_venv/bin/python" ]; then
  if ! command -v python3 >/dev/null; then
    need+=(python3 python3-venv)
  elif ! python3 -c 'import ensurepip, venv' 2>/dev/null; then
    need+=(python3-venv)
  fi
fi

if [ ${#need[@]} -gt 0 ]; then
  if ! command -v apt-get >/dev/null; then
    echo "scripts/test.sh: not a Debian/Ubuntu machine: install ${need[*]} (or their equivalents) yourself;" \
      "the tests that need them will fail and say so" >&2
  else
    if [ "$(id -u)" -eq 0 ]; then
      as_root=()
    elif command -v sudo >/dev/null; then
      as_root=(sudo)
    else
      echo "scripts/test.sh: the tests need ${need[*]}; install them as root:" \
        "apt-get update && apt-get install -y ${need[*]}" >&2
      exit 1
    fi
    echo "scripts/test.sh: installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    "${as_root[@]}" apt-get update -qq
    "${as_root[@]}" apt-get install -y -qq "${need[@]}"
  fi
fi

# tritonclient[http], pinned in tests/clients/requirements.txt, into the client venv (once).
requirements=tests/clients/requirements.txt
if ! cmp -s "$requirements" "$client_venv/seg3d-requirements.txt" 2>/dev/null; then
  echo "scripts/test.sh: installing $(grep -v '^#' "$requirements" | xargs) into $client_venv"
  python3 -m venv "$client_venv"
  "$client_venv/bin/pip" install --quiet --disable-pip-version-check -r "$requirements"
  cp "$requirements" "$client_venv/seg3d-requirements.txt"
fi
export SEG3D_CLIENT_PYTHON="$client_venv/bin/python"

# The Vulkan loader wants a runtime folder; a bare container has none.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/seg3d-xdg-runtime}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"

# --no-fail-fast: a failing test binary does not hide the results of the others.
exec cargo test --workspace --locked --no-fail-fast "$@"
