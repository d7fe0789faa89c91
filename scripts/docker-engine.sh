#!/usr/bin/env bash
# What the container test needs, for CI and for anyone who wants to run it:
#
#   scripts/docker-engine.sh install   # docker.io, debootstrap and the compose plugin (Debian; root)
#   scripts/docker-engine.sh start     # start dockerd unless an engine answers; prints its pid file if it did
#   scripts/docker-engine.sh stop      # stop the dockerd that `start` started
#
# Debian 12's own docker-compose is the retired Python v1, which refuses our compose file's
# top-level `name:`; the Go plugin from Debian 13's docker-compose package (it needs only
# libc6 >= 2.34) works on Debian 12, so it is taken from Debian 13's archive there.
# TENDRIL_DOCKER_STORAGE_DRIVER (default vfs: it works in any container or VM, at the cost of disk).
set -euo pipefail

PIDFILE=/run/tendril-dockerd.pid
LOG=/var/log/tendril-dockerd.log
PLUGIN_DIR=/usr/local/lib/docker/cli-plugins

say() { printf '[docker-engine] %s\n' "$*" >&2; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

mirror() {
  local uri
  uri="$(sed -n 's/^URIs:[[:space:]]*\([^[:space:]]*\).*/\1/p' /etc/apt/sources.list.d/debian.sources 2>/dev/null | head -n1)"
  [ -n "$uri" ] || uri="$(awk '$1 == "deb" {print $2; exit}' /etc/apt/sources.list 2>/dev/null)"
  echo "${uri:-http://deb.debian.org/debian}"
}

compose_plugin_from_trixie() {
  local tmp
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' RETURN
  mkdir -p "$tmp/parts" "$tmp/lists/partial"
  printf 'Types: deb\nURIs: %s\nSuites: trixie\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
    "$(mirror)" >"$tmp/parts/trixie.sources"
  local apt=(-o Dir::Etc::SourceList=/dev/null -o "Dir::Etc::SourceParts=$tmp/parts" -o "Dir::State::Lists=$tmp/lists")
  apt-get -qq "${apt[@]}" update
  (cd "$tmp" && apt-get -qq "${apt[@]}" download docker-compose 2>/dev/null)
  dpkg-deb -x "$tmp"/docker-compose_*.deb "$tmp/x"
  as_root install -D -m 0755 "$tmp/x/usr/libexec/docker/cli-plugins/docker-compose" "$PLUGIN_DIR/docker-compose"
}

install_all() {
  local missing=()
  command -v dockerd >/dev/null || missing+=(docker.io)
  command -v debootstrap >/dev/null || missing+=(debootstrap)
  if [ ${#missing[@]} -gt 0 ]; then
    say "installing ${missing[*]}"
    as_root apt-get update -qq
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  fi
  if ! docker compose version >/dev/null 2>&1; then
    if apt-cache policy docker-compose 2>/dev/null | grep -q 'Candidate: 2\.'; then
      as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker-compose >/dev/null
    else
      say "installing the compose plugin from Debian 13's docker-compose package"
      compose_plugin_from_trixie
    fi
  fi
  docker compose version >&2
}

start() {
  if docker info >/dev/null 2>&1; then
    say "an engine already answers"
    return
  fi
  say "starting dockerd (storage driver ${TENDRIL_DOCKER_STORAGE_DRIVER:-vfs}; log $LOG)"
  as_root sh -c "nohup dockerd --storage-driver='${TENDRIL_DOCKER_STORAGE_DRIVER:-vfs}' --pidfile '$PIDFILE' >'$LOG' 2>&1 &"
  for _ in $(seq 120); do
    if docker info >/dev/null 2>&1; then echo "$PIDFILE"; return; fi
    sleep 0.5
  done
  say "error: dockerd did not answer within 60 s; the end of $LOG:"
  tail -n 20 "$LOG" >&2
  exit 1
}

stop() {
  [ -f "$PIDFILE" ] || return 0
  local pid
  pid="$(cat "$PIDFILE")"
  as_root kill "$pid" 2>/dev/null || true
  for _ in $(seq 60); do kill -0 "$pid" 2>/dev/null || return 0; sleep 0.5; done
  say "dockerd ($pid) did not stop within 30 s"
}

case "${1:-}" in
  install) install_all ;;
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 install|start|stop" >&2; exit 2 ;;
esac
