#!/usr/bin/env bash
# Installs Debian's chromium (headless, for the HTML viewer's test) when it is not there yet.
# Tools that download their own browser builds cannot reach them here; the Debian package can.
set -euo pipefail
if command -v chromium >/dev/null 2>&1; then
  exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends chromium >/dev/null
command -v chromium
