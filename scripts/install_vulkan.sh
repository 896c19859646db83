#!/usr/bin/env bash
# Installs the software Vulkan driver SAPIEN needs (Mesa >= 25 lavapipe from bookworm-backports),
# but only when SAPIEN finds no render device. Safe to run twice: a second run installs nothing.
set -euo pipefail
PY="${1:-.venv/bin/python}"

has_render_device() {
    "$PY" - <<'PYEOF' >/dev/null 2>&1
import sapien
sapien.render.RenderSystem()   # raises "failed to find a rendering device" without a usable Vulkan ICD
PYEOF
}

if has_render_device; then
    echo "[vulkan] SAPIEN finds a render device: nothing to install"
    exit 0
fi

if [ "$(id -u)" != 0 ]; then
    echo "[vulkan] SAPIEN finds no render device and this is not root: install Mesa's Vulkan driver" >&2
    echo "         from bookworm-backports by hand (apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1)" >&2
    exit 1
fi

# Add the backports suite next to the existing Debian sources, reusing their mirror and keyring.
if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    mirror=$(grep -rhs -m1 -E '^URIs: .*debian/?$' /etc/apt/sources.list.d/*.sources | awk '{print $2}' | head -n1)
    if [ -z "$mirror" ]; then
        mirror=$(grep -hs -m1 -E '^deb .*debian/? bookworm' /etc/apt/sources.list | awk '{print $2}' | head -n1)
    fi
    [ -n "$mirror" ] || { echo "[vulkan] cannot find the Debian mirror in apt's sources" >&2; exit 1; }
    cat > /etc/apt/sources.list.d/bookworm-backports.sources <<SRC
Types: deb
URIs: $mirror
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
    echo "[vulkan] added bookworm-backports ($mirror)"
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 libegl-mesa0 libegl1 >/dev/null
if has_render_device; then
    echo "[vulkan] installed Mesa's software Vulkan from bookworm-backports: SAPIEN finds a render device"
else
    echo "[vulkan] Mesa's Vulkan is installed but SAPIEN still finds no render device" >&2
    exit 1
fi
