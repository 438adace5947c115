#!/usr/bin/env bash
# Install skyhold services on a Raspberry Pi (Raspberry Pi OS / Debian, systemd).
#
# usage: sudo deploy/install-pi.sh [options] [SERVICE...]
#   SERVICE      any of vision bridge emulator router (default: vision bridge)
#   --source P   what pip installs: a source tree or a wheel (default: this repository)
#   --root DIR   install into DIR instead of / (staging, tests): no user, no systemctl
#   --no-venv    do not create/update the venv in /opt/skyhold
#   --no-start   install and enable, but do not start now
# What it does: the skyhold user (in video and dialout) via sysusers.d; apt's python3-numpy,
# python3-opencv and python3-picamera2 (where apt has it); a venv in /opt/skyhold that sees
# them, with skyhold and its core dependencies (numpy pinned to apt's); /etc/skyhold/skyhold.env
# (kept if present), Zenoh configs in /etc/skyhold/zenoh/, /etc/skyhold/certs/ (empty;
# see deploy/certs/make-certs.sh); the units; daemon-reload, enable --now.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(dirname "$HERE")"
SOURCE="$REPO"; ROOT=""; VENV=1; START=1; SERVICES=()
while [ $# -gt 0 ]; do
    case "$1" in
        --source) SOURCE="$2"; shift 2 ;;
        --root) ROOT="$(realpath -m "$2")"; shift 2 ;;
        --no-venv) VENV=0; shift ;;
        --no-start) START=0; shift ;;
        -h|--help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        vision|bridge|emulator|router) SERVICES+=("$1"); shift ;;
        *) echo "install-pi: unknown argument '$1'" >&2; exit 2 ;;
    esac
done
[ "${#SERVICES[@]}" -gt 0 ] || SERVICES=(vision bridge)
[ -n "$ROOT" ] || [ "$(id -u)" -eq 0 ] || { echo "install-pi: run as root (sudo)" >&2; exit 1; }
say() { echo "install-pi: $*" >&2; }

# 1. user and groups
install -D -m 644 "$HERE/systemd/skyhold.sysusers.conf" "$ROOT/usr/lib/sysusers.d/skyhold.conf"
if [ -z "$ROOT" ]; then
    if command -v systemd-sysusers >/dev/null; then
        systemd-sysusers /usr/lib/sysusers.d/skyhold.conf
    else
        id skyhold >/dev/null 2>&1 || useradd --system --home-dir /var/lib/skyhold \
            --shell /usr/sbin/nologin skyhold
        usermod -a -G video,dialout skyhold
    fi
fi

# 2. the venv. numpy, OpenCV and picamera2 come from apt (python3-picamera2 and apt's
# simplejpeg are built against apt's numpy: a pip numpy over it breaks the camera), seen
# through --system-site-packages. pip installs skyhold's core dependencies only (no extra:
# no numba, matplotlib or foxglove-sdk), under a constraints file that pins numpy to the
# apt version, so pip can never replace it (a package that needs another numpy fails the
# install instead of breaking the camera).
if [ "$VENV" -eq 1 ]; then
    if [ -z "$ROOT" ] && command -v apt-get >/dev/null; then
        pkgs=(python3-venv python3-numpy python3-opencv)
        apt-cache show python3-picamera2 >/dev/null 2>&1 && pkgs+=(python3-picamera2)
        missing=()
        for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
        if [ "${#missing[@]}" -gt 0 ]; then
            DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
        fi
    fi
    VPY="$ROOT/opt/skyhold/bin/python"
    [ -x "$VPY" ] || python3 -m venv --system-site-packages "$ROOT/opt/skyhold"
    NUMPY="$("$VPY" -c 'import numpy; print(numpy.__version__)' 2>/dev/null || true)"
    [ -n "$NUMPY" ] || { say "no numpy from apt (apt-get install python3-numpy)"; exit 1; }
    "$VPY" -c 'import cv2' 2>/dev/null || say "warning: no cv2 (apt-get install python3-opencv): vision will not start"
    CONSTRAINTS="$(mktemp)"; trap 'rm -f "$CONSTRAINTS"' EXIT
    echo "numpy==$NUMPY" >"$CONSTRAINTS"
    WHAT="$SOURCE"  # the emulator service also needs numba (the `emulator` extra)
    for s in "${SERVICES[@]}"; do [ "$s" != emulator ] || WHAT="$SOURCE[emulator]"; done
    "$VPY" -m pip install --upgrade --upgrade-strategy only-if-needed \
        --constraint "$CONSTRAINTS" "$WHAT"
    after="$("$VPY" -c 'import numpy; print(numpy.__version__, numpy.__file__)')"
    say "numpy $after"
    "$ROOT/opt/skyhold/bin/skyhold" --version
    if ! "$VPY" -c 'import skyhold.plant_emulator.fwcore as f; f.library_path()' 2>/dev/null; then
        say "note: the firmware core was not built (no C compiler); only the emulator needs it"
    fi
fi

# 3. configuration (an existing env file is the user's: keep it)
install -d -m 755 "$ROOT/etc/skyhold" "$ROOT/etc/skyhold/zenoh" "$ROOT/etc/skyhold/zenoh/secure"
install -d -m 750 "$ROOT/etc/skyhold/certs"
if [ -e "$ROOT/etc/skyhold/skyhold.env" ]; then
    install -m 644 "$HERE/systemd/skyhold.env" "$ROOT/etc/skyhold/skyhold.env.new"
    say "kept /etc/skyhold/skyhold.env; the shipped one is skyhold.env.new"
else
    install -m 644 "$HERE/systemd/skyhold.env" "$ROOT/etc/skyhold/skyhold.env"
fi
install -m 644 "$HERE"/zenoh/*.json5 "$ROOT/etc/skyhold/zenoh/"
install -m 644 "$HERE"/zenoh/secure/*.json5 "$ROOT/etc/skyhold/zenoh/secure/"
if [ -z "$ROOT" ]; then chgrp skyhold "$ROOT/etc/skyhold/certs"; fi

# 4. units
for s in "${SERVICES[@]}"; do
    install -D -m 644 "$HERE/systemd/skyhold-$s.service" "$ROOT/etc/systemd/system/skyhold-$s.service"
done
if [ -z "$ROOT" ]; then
    systemctl daemon-reload
    units=("${SERVICES[@]/#/skyhold-}")
    if [ "$START" -eq 1 ]; then systemctl enable --now "${units[@]}"; else systemctl enable "${units[@]}"; fi
    say "installed ${units[*]}; logs: journalctl -u skyhold-vision -f"
else
    say "staged into $ROOT"
fi
