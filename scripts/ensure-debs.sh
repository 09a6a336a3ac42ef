#!/usr/bin/env bash
# Installs the Debian packages named on the command line when any is missing, if it can (root and
# apt-get). Otherwise one line names the exact install command; with --require that also fails,
# for a target that cannot work without them (make firmware), and without it the caller goes on.
set -euo pipefail
require=0
if [ "${1:-}" = "--require" ]; then require=1; shift; fi
missing=()
if command -v dpkg-query >/dev/null; then
  for pkg in "$@"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  done
else
  # not Debian: the packages cannot be checked by name, so check the command each brings
  for pkg in "$@"; do
    case "$pkg" in
      gcc-arm-none-eabi) tool=arm-none-eabi-gcc ;;
      libnewlib-arm-none-eabi) continue ;;  # a C library, no command (arm-none-eabi-gcc finds it or fails)
      *) tool=$pkg ;;  # qemu-system-arm, valgrind, clang-format: the command is the package's name
    esac
    command -v "$tool" >/dev/null || missing+=("$tool")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "pqlf: no dpkg-query, and ${missing[*]} not on PATH: install your system's packages for them" \
      "(Debian: apt-get install -y $*)" >&2
    exit $(( require ))
  fi
  exit 0
fi
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "pqlf: missing Debian packages: install with: sudo apt-get install -y ${missing[*]}" >&2
  exit $(( require ))
fi
echo "installing Debian packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
