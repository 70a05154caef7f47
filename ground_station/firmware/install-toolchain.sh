#!/usr/bin/env bash
# Install the AVR toolchain and simulator the firmware tests need (Debian/Ubuntu, as root).
#
#   gcc-avr avr-libc        build ppm.c for the ATmega328P (Arduino Nano)
#   simavr libsimavr-dev    run the built ELF in a simulator (tests/ground_station/test_firmware.py)
#   libsimavrparts1         simavr's peripheral parts (uart_pty), needed by libsimavr-dev
#   gcc libelf-dev pkg-config   build the simavr harness (sim/harness.c) on the host
#   avrdude                 flash a real Nano (docs/hardware.md); optional here
#
# Idempotent and non-interactive: packages already installed are left alone; `apt-get update`
# runs only when a package cannot be found in the current lists. Called by .ci/run as root.
set -euo pipefail

REQUIRED=(gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1 gcc libelf-dev pkg-config)
OPTIONAL=(avrdude)

if [ "$(id -u)" != 0 ]; then
  echo "install-toolchain.sh: run as root (sudo $0)" >&2
  exit 1
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-toolchain.sh: no apt-get; install ${REQUIRED[*]} with your package manager" >&2
  exit 1
fi

export DEBIAN_FRONTEND=noninteractive

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
available() { [ -n "$(apt-cache policy "$1" 2>/dev/null | awk '/Candidate:/ {print $2}' | grep -v '(none)')" ]; }

missing=()
for p in "${REQUIRED[@]}" "${OPTIONAL[@]}"; do
  installed "$p" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-toolchain.sh: AVR toolchain already installed"
  exit 0
fi

updated=0
for p in "${missing[@]}"; do
  if ! available "$p" && [ $updated = 0 ]; then
    apt-get update -qq
    updated=1
  fi
done

want=()
for p in "${missing[@]}"; do
  if available "$p"; then
    want+=("$p")
  elif printf '%s\n' "${REQUIRED[@]}" | grep -qx "$p"; then
    echo "install-toolchain.sh: package $p not found in the apt sources" >&2
    exit 1
  else
    echo "install-toolchain.sh: optional package $p not available; skipping" >&2
  fi
done

apt-get install -y -qq --no-install-recommends "${want[@]}"
echo "install-toolchain.sh: installed ${want[*]}"
