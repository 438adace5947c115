#!/usr/bin/env bash
# Install skyhold services on a Raspberry Pi (Raspberry Pi OS / Debian, systemd).
#
# usage: sudo deploy/install-pi.sh [options] [SERVICE...]
#   SERVICE      any of vision bridge emulator router (default: vision bridge)
#   --source P   what pip installs: a source tree or a wheel (default: this repository)
#   --root DIR   install into DIR instead of / (staging, tests): no user, no systemctl
#   --no-venv    do not create/update the venv in /opt/skyhold
#   --no-start   install and enable, but do not start now
# What it does: the skyhold user (in video and dialout) via sysusers.d; a venv in
# /opt/skyhold that also sees the system's python3-picamera2; /etc/skyhold/skyhold.env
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

# 2. the venv (system site packages: picamera2 comes from apt on a Pi)
if [ "$VENV" -eq 1 ]; then
    if [ -z "$ROOT" ] && command -v apt-get >/dev/null; then
        pkgs=(python3-venv python3-pip)
        apt-cache show python3-picamera2 >/dev/null 2>&1 && pkgs+=(python3-picamera2)
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${pkgs[@]}"
    fi
    [ -x "$ROOT/opt/skyhold/bin/python" ] || python3 -m venv --system-site-packages "$ROOT/opt/skyhold"
    "$ROOT/opt/skyhold/bin/pip" install --upgrade "$SOURCE"
    "$ROOT/opt/skyhold/bin/skyhold" --version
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
