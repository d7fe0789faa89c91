#!/usr/bin/env bash
# Builds the project's image (tendril:local unless named) from deploy/Dockerfile.
#
#   deploy/build-image.sh [IMAGE]
#
# The Dockerfile's base (python:3.12-slim-trixie) is used when it can be pulled.
# Where no registry answers, a Debian 13 base is built from Debian packages
# (debootstrap, from the mirror this machine's apt uses) once and reused:
# tendril-base:trixie. Behind a TLS-inspecting proxy, TENDRIL_EXTRA_CA=FILE adds
# that proxy's CA bundle to the base's trust (a base built here always trusts
# this host's bundle, since its build downloads through this host's network).
#
# Environment: TENDRIL_IMAGE (the image's name), TENDRIL_BASE_IMAGE (a base to
# use as it is), TENDRIL_EXTRA_CA, TENDRIL_DEBIAN_MIRROR (default: the first
# URI of /etc/apt/sources.list.d/debian.sources or /etc/apt/sources.list).
# Safe to run again: an unchanged tree rebuilds from Docker's cache.
set -euo pipefail
cd "$(dirname "$0")/.."

image="${1:-${TENDRIL_IMAGE:-tendril:local}}"
default_base="$(sed -n 's/^ARG PYTHON_IMAGE=//p' deploy/Dockerfile)"
built_base="tendril-base:trixie"
host_bundle=/etc/ssl/certs/ca-certificates.crt

say() { printf '[build-image] %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

command -v docker >/dev/null || die "docker is not installed (Debian: apt-get install docker.io)"
docker info >/dev/null 2>&1 || die "no Docker engine answers (start one: dockerd, or systemctl start docker)"
if [ -n "${TENDRIL_EXTRA_CA:-}" ] && [ ! -f "$TENDRIL_EXTRA_CA" ]; then
  die "TENDRIL_EXTRA_CA=$TENDRIL_EXTRA_CA is not a file"
fi

debian_mirror() {
  if [ -n "${TENDRIL_DEBIAN_MIRROR:-}" ]; then echo "$TENDRIL_DEBIAN_MIRROR"; return; fi
  local uri
  uri="$(sed -n 's/^URIs:[[:space:]]*\([^[:space:]]*\).*/\1/p' /etc/apt/sources.list.d/debian.sources 2>/dev/null | head -n1)"
  [ -n "$uri" ] || uri="$(awk '$1 == "deb" {print $2; exit}' /etc/apt/sources.list 2>/dev/null)"
  echo "${uri:-http://deb.debian.org/debian}"
}

# A Debian 13 root with python3 and a venv on PATH (the Dockerfile calls python and pip),
# imported as an image. Trusts this host's CA bundle (and TENDRIL_EXTRA_CA).
build_debian_base() {
  command -v debootstrap >/dev/null || die "no base image can be pulled and debootstrap is missing (apt-get install debootstrap)"
  [ "$(id -u)" = 0 ] || die "building a base with debootstrap needs root"
  local root mirror
  root="$(mktemp -d /tmp/tendril-base.XXXXXX)"
  chmod 0755 "$root"  # it becomes the image's /, which every user must be able to enter
  trap 'rm -rf "$root"' RETURN
  mirror="$(debian_mirror)"
  say "no registry answers for $default_base: building $built_base from $mirror (debootstrap, a few minutes)"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates trixie "$root" "$mirror" >/dev/null
  install -m 0644 "$host_bundle" "$root/etc/ssl/certs/ca-certificates.crt"
  [ -z "${TENDRIL_EXTRA_CA:-}" ] || cat "$TENDRIL_EXTRA_CA" >>"$root/etc/ssl/certs/ca-certificates.crt"
  chroot "$root" python3 -m venv /opt/venv
  chroot "$root" apt-get clean
  rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin
  tar -C "$root" -c . | docker import \
    --change 'ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt PIP_CERT=/etc/ssl/certs/ca-certificates.crt' \
    --change 'CMD ["python3"]' - "$built_base" >/dev/null
}

# The pullable base with an extra CA bundle in its trust.
with_extra_ca() {
  local base="$1" context
  context="$(mktemp -d)"
  trap 'rm -rf "$context"' RETURN
  cat "$host_bundle" "$TENDRIL_EXTRA_CA" >"$context/ca-certificates.crt"
  printf 'FROM %s\nCOPY ca-certificates.crt /etc/ssl/certs/ca-certificates.crt\nENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt PIP_CERT=/etc/ssl/certs/ca-certificates.crt\n' \
    "$base" >"$context/Dockerfile"
  docker build -q -t tendril-base:extra-ca "$context" >/dev/null
  echo tendril-base:extra-ca
}

if [ -n "${TENDRIL_BASE_IMAGE:-}" ]; then
  base="$TENDRIL_BASE_IMAGE"
elif docker image inspect "$default_base" >/dev/null 2>&1 || docker pull -q "$default_base" >/dev/null 2>&1; then
  base="$default_base"
  [ -z "${TENDRIL_EXTRA_CA:-}" ] || base="$(with_extra_ca "$base")"
else
  if docker image inspect "$built_base" >/dev/null 2>&1; then
    say "reusing $built_base (docker image rm $built_base to build it again)"
  else
    build_debian_base
  fi
  base="$built_base"
fi

say "building $image on $base"
start=$(date +%s)
docker build -f deploy/Dockerfile --build-arg "PYTHON_IMAGE=$base" -t "$image" .
say "built $image in $(( $(date +%s) - start )) s"
