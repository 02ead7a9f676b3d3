#!/usr/bin/env bash
# What `make test` needs besides the Rust toolchain, brought onto the machine when missing:
#   - rustfmt and clippy (rustup components of the machine's toolchain);
#   - Node.js and npm (the dashboard build and its browser tests);
#   - Debian's Chromium (/usr/bin/chromium, driven by playwright-core in web/tests/);
#   - a running single-node Slurm (munge, slurm-wlm; .ci/slurm-up.sh) for tests/slurm.rs;
#   - schemathesis and openapi-spec-validator (PyPI, pinned in .ci/requirements.txt) in a
#     virtual environment under target/ci-venv, for the API fuzzing (.ci/fuzz-api.sh).
# Debian packages are installed with apt-get when this runs as root or with password-less sudo;
# otherwise it stops at once and prints the one command to run. SHEARLAB_INSTALL=never turns
# installing off (it then only checks). Nothing is installed that is already there, so on a
# prepared machine this takes well under a second.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'test-deps: %s\n' "$*" >&2; }

if ! command -v cargo >/dev/null 2>&1; then
    say "cargo is missing: install the Rust toolchain (https://rustup.rs), then run make test again"
    exit 1
fi
if ! cargo fmt --version >/dev/null 2>&1 || ! cargo clippy --version >/dev/null 2>&1; then
    if command -v rustup >/dev/null 2>&1; then
        say "adding rustfmt and clippy to the toolchain"
        rustup component add rustfmt clippy >/dev/null
    else
        say "rustfmt or clippy is missing and there is no rustup to add them"
        exit 1
    fi
fi

# Debian packages: the binary that must exist and the package that brings it.
packages=()
[ -x "${CHROMIUM:-/usr/bin/chromium}" ] || packages+=(chromium)
command -v node >/dev/null 2>&1 || packages+=(nodejs)
command -v npm >/dev/null 2>&1 || packages+=(npm)
python3 -c 'import venv, ensurepip' >/dev/null 2>&1 || packages+=(python3-venv)

if [ ${#packages[@]} -gt 0 ]; then
    cmd="apt-get install -y ${packages[*]}"
    if [ "${SHEARLAB_INSTALL:-auto}" = never ]; then
        say "missing: ${packages[*]}. Run: sudo $cmd"
        exit 1
    fi
    if [ "$(id -u)" -eq 0 ]; then
        sudo=()
    elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
        sudo=(sudo)
    else
        say "missing: ${packages[*]}, and this user may not install packages. Run: sudo $cmd"
        exit 1
    fi
    say "installing ${packages[*]} (Debian packages)"
    export DEBIAN_FRONTEND=noninteractive
    "${sudo[@]}" apt-get update -qq
    "${sudo[@]}" apt-get install -y -qq "${packages[@]}" >/dev/null
fi

# schemathesis for the API fuzzing, pinned, in the project's own virtual environment.
venv=target/ci-venv
if ! "$venv/bin/python" -c 'import schemathesis, openapi_spec_validator' >/dev/null 2>&1 \
    || ! cmp -s .ci/requirements.txt "$venv/requirements.txt"; then
    say "installing schemathesis into $venv"
    mkdir -p target
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r .ci/requirements.txt
    cp .ci/requirements.txt "$venv/requirements.txt"
fi

# A single-node Slurm cluster for the Slurm executor's tests (tests/slurm.rs): installed and
# started when it is not up (SHEARLAB_SLURM_TESTS=0 skips it and those tests).
bash .ci/slurm-up.sh
