#!/usr/bin/env bash
# Idempotent Docker set-up for machines without a running engine or a registry
# (see shared/guides/docker-on-these-machines.md):
#   1. install docker.io, docker-compose (v1.29) and debootstrap from Debian if missing;
#   2. start a private dockerd (vfs, no iptables, no default bridge) unless one answers;
#   3. make the base image skyhold-base:bookworm-cc by debootstrap, caching the rootfs
#      tarball under /var/cache/skyhold so later runs only `docker import` it.
#
# usage: deploy/ci/docker-up.sh [up|pi|down|env]
#   up   (default) do all of the above; prints `export DOCKER_HOST=...` last
#   pi   up, and also the image skyhold-base:bookworm-pi: the same debootstrap plus apt's
#        python3-numpy and python3-opencv, standing in for Raspberry Pi OS (the test of
#        deploy/install-pi.sh); cached as skyhold-base-bookworm-pi.tar
#   down stop the private daemon (by the PID in its pidfile)
#   env  print the `export DOCKER_HOST=...` line
# Environment: SKYHOLD_DOCKER_DIR (default /tmp/skyhold-docker),
#              SKYHOLD_CACHE_DIR (default /var/cache/skyhold),
#              SKYHOLD_BASE_IMAGE (default skyhold-base:bookworm-cc),
#              SKYHOLD_PI_BASE_IMAGE (default skyhold-base:bookworm-pi),
#              SKYHOLD_DEBIAN_MIRROR (default http://deb.debian.org/debian).
set -euo pipefail

DIR="${SKYHOLD_DOCKER_DIR:-/tmp/skyhold-docker}"
CACHE="${SKYHOLD_CACHE_DIR:-/var/cache/skyhold}"
BASE="${SKYHOLD_BASE_IMAGE:-skyhold-base:bookworm-cc}"
MIRROR="${SKYHOLD_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
SOCK="$DIR/docker.sock"
PIDFILE="$DIR/pid"
TARBALL="$CACHE/skyhold-base-bookworm-cc.tar"
PI_BASE="${SKYHOLD_PI_BASE_IMAGE:-skyhold-base:bookworm-pi}"
PI_TARBALL="$CACHE/skyhold-base-bookworm-pi.tar"
INCLUDE="python3,python3-venv,ca-certificates,gcc,libc6-dev"
PI_INCLUDE="$INCLUDE,python3-numpy,python3-opencv"
export DOCKER_HOST="unix://$SOCK"

log() { echo "docker-up: $*" >&2; }

need_root() {
    if [ "$(id -u)" -ne 0 ]; then log "must run as root"; exit 1; fi
}

install_packages() {
    local missing=()
    command -v dockerd >/dev/null || missing+=(docker.io)
    command -v docker-compose >/dev/null || missing+=(docker-compose)
    command -v debootstrap >/dev/null || missing+=(debootstrap)
    if [ "${#missing[@]}" -gt 0 ]; then
        log "installing ${missing[*]}"
        apt-get update -q >&2
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >&2
    fi
}

daemon_up() { docker info >/dev/null 2>&1; }

start_daemon() {
    if daemon_up; then log "dockerd already answers on $SOCK"; return; fi
    mkdir -p "$DIR/data"
    if [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null; then
        log "dockerd pid $(cat "$PIDFILE") is running but not answering yet"
    else
        rm -f "$PIDFILE" "$SOCK"
        log "starting dockerd (data $DIR/data, log $DIR/dockerd.log)"
        setsid dockerd --data-root "$DIR/data" --storage-driver=vfs \
            --iptables=false --ip6tables=false --bridge=none \
            --exec-root "$DIR/exec" --pidfile "$PIDFILE" \
            --host "unix://$SOCK" >"$DIR/dockerd.log" 2>&1 </dev/null 9>&- &
    fi
    for _ in $(seq 1 120); do
        if daemon_up; then log "dockerd is up"; return; fi
        sleep 0.5
    done
    log "dockerd did not answer within 60 s; last log lines:"
    tail -n 20 "$DIR/dockerd.log" >&2 || true
    exit 1
}

# make_image TAG TARBALL INCLUDES: debootstrap bookworm with INCLUDES (cached as TARBALL)
make_image() {
    local tag="$1" tarball="$2" include="$3"
    if docker image inspect "$tag" >/dev/null 2>&1; then
        log "base image $tag present"; return
    fi
    mkdir -p "$CACHE"
    if [ ! -s "$tarball" ]; then
        local root="$DIR/rootfs"
        rm -rf "$root"
        log "debootstrap bookworm into $root for $tag (a minute or more)"
        debootstrap --variant=minbase --include="$include" \
            bookworm "$root" "$MIRROR" >"$DIR/debootstrap.log" 2>&1 || {
            tail -n 20 "$DIR/debootstrap.log" >&2; exit 1; }
        # Downloads here pass through certificates the host trusts: give them to the image.
        cp /etc/ssl/certs/ca-certificates.crt "$root/etc/ssl/certs/ca-certificates.crt"
        rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
        tar -C "$root" -cf "$tarball.partial" .
        mv "$tarball.partial" "$tarball"
        rm -rf "$root"
    else
        log "using cached $tarball"
    fi
    docker import "$tarball" "$tag" >/dev/null
    log "imported $tag"
}

make_base_image() { make_image "$BASE" "$TARBALL" "$INCLUDE"; }

stop_daemon() {
    if [ -f "$PIDFILE" ]; then
        local pid; pid="$(cat "$PIDFILE")"
        if kill -0 "$pid" 2>/dev/null; then
            log "stopping dockerd pid $pid"
            kill "$pid"
            for _ in $(seq 1 60); do kill -0 "$pid" 2>/dev/null || break; sleep 0.5; done
            kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
        fi
        rm -f "$PIDFILE"
    fi
}

case "${1:-up}" in
    up|pi) need_root; mkdir -p "$DIR"
        want=("$BASE"); [ "${1:-up}" = up ] || want+=("$PI_BASE")
        present=1
        for tag in "${want[@]}"; do
            docker image inspect "$tag" >/dev/null 2>&1 || present=0
        done
        # already set up (by this or a concurrent run): nothing to do, no lock needed
        if command -v docker >/dev/null && daemon_up && [ "$present" -eq 1 ]; then
            log "dockerd answers on $SOCK and ${want[*]} present"
        else
            # concurrent runs: one sets up, the others wait (dockerd must not inherit fd 9)
            exec 9>"$DIR/up.lock"; flock 9
            install_packages; start_daemon; make_base_image
            [ "${1:-up}" = up ] || make_image "$PI_BASE" "$PI_TARBALL" "$PI_INCLUDE"
            exec 9>&-
        fi
        echo "export DOCKER_HOST=$DOCKER_HOST" ;;
    down) stop_daemon ;;
    env) echo "export DOCKER_HOST=$DOCKER_HOST" ;;
    *) echo "usage: $0 [up|pi|down|env]" >&2; exit 2 ;;
esac
