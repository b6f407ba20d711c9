#!/usr/bin/env bash
# Adds the MIKASA-Robo tasks to .venv (docs/tasks.md, "MIKASA-Robo"): the mikasa extra, the three wheels that must go
# in with --no-deps, and a software Vulkan recent enough for SAPIEN, unpacked into the venv; idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
VENV=${MINDMAP_VENV:-.venv}
PY="$VENV/bin/python"
stamp="$VENV/.mindmap-mikasa-$(sha1sum pyproject.toml tools/setup_mikasa.sh | sha1sum | cut -c1-12)"
if [ -f "$stamp" ]; then exit 0; fi
# their own pins (torch 2.2.1 with CUDA, numpy 1.23.5, sapien 3.0.0b1 which refuses a CPU render device) are wrong
# here: the extra lists what they need, numpy<2 in the same command, then the three wheels without dependencies
"$PY" -m pip install -q -e ".[test,mikasa]" "numpy<2"
"$PY" -m pip install -q --no-deps "mani_skill==3.0.0b15" "mikasa-robo-suite==1.0.0" "sapien==3.0.3"
# Mesa's lavapipe from bookworm-backports (Debian 12's own 22.3 is refused by SAPIEN), unpacked, not installed
MESA="$VENV/mesa-lavapipe"
if [ -z "${VK_ICD_FILENAMES:-}" ] && [ ! -f "$MESA/lvp_icd.json" ]; then
    command -v apt-get >/dev/null || { echo "tools/setup_mikasa.sh: no apt-get here; install Mesa >= 24's lavapipe" \
        "(mesa-vulkan-drivers) and set VK_ICD_FILENAMES to its lvp_icd json" >&2; exit 2; }
    work=$(mktemp -d)
    trap 'rm -rf "$work"' EXIT
    mkdir -p "$work/lists/partial" "$work/archives/partial"
    printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' \
        /usr/share/keyrings/debian-archive-keyring.gpg > "$work/backports.sources"
    apt_opts=(-o "Dir::Etc::sourcelist=$work/backports.sources" -o Dir::Etc::sourceparts=- -o "Dir::State::Lists=$work/lists"
              -o "Dir::Cache::archives=$work/archives" -o Debug::NoLocking=1 -q)
    apt-get "${apt_opts[@]}" update >/dev/null
    (cd "$work" && apt-get "${apt_opts[@]}" download mesa-vulkan-drivers/bookworm-backports libdrm2/bookworm-backports \
        libdrm-amdgpu1/bookworm-backports >/dev/null 2>&1)
    mkdir -p "$MESA"
    for deb in "$work"/*.deb; do dpkg-deb -x "$deb" "$MESA/root"; done
    lib="$(cd "$MESA/root/usr/lib/x86_64-linux-gnu" && pwd)/libvulkan_lvp.so"
    sed "s#\"libvulkan_lvp.so\"#\"$lib\"#" "$MESA/root/usr/share/vulkan/icd.d/lvp_icd.json" > "$MESA/lvp_icd.json"
    echo "Mesa lavapipe $(ls "$work" | grep -o 'mesa-vulkan-drivers_[^_]*') in $MESA"
fi
touch "$stamp"
