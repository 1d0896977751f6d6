#!/usr/bin/env bash
# System libraries the wheels need: EGL/OSMesa for headless pyrender, libusb and libgomp for
# open3d, redis-server for the session store's tests, Qt's for the desktop client.
# Installed with apt when run as root.
set -euo pipefail
PKGS=(libegl1 libgl1 libegl-mesa0 libosmesa6 libusb-1.0-0 libgomp1 redis-server)
# Qt's own libraries, for the desktop client and its offscreen tests; the xcb ones are what a
# start on an X desktop needs besides (Qt's xcb platform plugin will not load without them).
QT_PKGS=(libxkbcommon0 libfontconfig1 libglib2.0-0 libdbus-1-3 libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1)
# The README's screenshots are made from a real X window (scripts/qt_screenshots.py): a virtual
# X server, a driver for its mouse and keys, and ImageMagick's `import` to capture the screen.
SCREENSHOT_PKGS=(xvfb xdotool imagemagick)
missing=()
for p in "${PKGS[@]}" "${QT_PKGS[@]}" "${SCREENSHOT_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "setup: installing ${missing[*]} with apt-get"
  apt-get update -qq || true
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
else
  echo "setup: missing system packages: ${missing[*]}" >&2
  echo "setup: install them with: sudo apt-get install ${missing[*]}" >&2
  exit 1
fi
