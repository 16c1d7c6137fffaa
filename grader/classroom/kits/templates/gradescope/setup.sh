#!/usr/bin/env bash
# Gradescope image setup, made by `grader kit gradescope` (docs/kits.md). Gradescope runs it once, as root, in
# /autograder/source (this zip, unpacked) on its Ubuntu base image, when the autograder is uploaded.
#
# Python: the grader needs 3.11 or newer. The Ubuntu 24.04 base image has 3.12 (used as it is); on 22.04 (3.10)
# Python 3.11 comes from the deadsnakes PPA, the usual source of newer Pythons for Ubuntu LTS, through apt like
# everything else here (no second package manager, no download outside apt and pip).
set -euo pipefail
cd "$(dirname "$0")"
# shellcheck source=/dev/null
. ./kit.env
export DEBIAN_FRONTEND=noninteractive
VENV=/opt/shader-grader

apt-get update
# Mesa's EGL driver: headless OpenGL (llvmpipe) without a GPU or a display
apt-get install -y --no-install-recommends ca-certificates libegl1 libegl-mesa0 libgl1-mesa-dri

python=""
for candidate in python3.13 python3.12 python3.11 python3; do
  if command -v "$candidate" >/dev/null \
     && "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    python=$candidate
    break
  fi
done
if [ -z "$python" ]; then
  apt-get install -y --no-install-recommends software-properties-common gpg-agent
  add-apt-repository -y ppa:deadsnakes/ppa
  apt-get update
  apt-get install -y --no-install-recommends python3.11 python3.11-venv
  python=python3.11
elif ! "$python" -c 'import ensurepip' 2>/dev/null; then
  apt-get install -y --no-install-recommends "$(basename "$python")-venv"
fi

"$python" -m venv "$VENV"
"$VENV/bin/pip" install --no-cache-dir --upgrade pip
"$VENV/bin/pip" install --no-cache-dir ./shader_grader-*.whl
ln -sf "$VENV/bin/grader" /usr/local/bin/grader

# render the assignment's reference images once, now, so each submission only renders the student's program
export GRADER_CACHE_DIR="$VENV/cache"
grader warm --assignment "$ASSIGNMENT"  # the references do not depend on the profile
