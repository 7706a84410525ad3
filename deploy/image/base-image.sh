#!/usr/bin/env bash
# Build coopsearch-base:bookworm, a Debian bookworm root with python3, from Debian's packages
# alone: debootstrap (minbase), then docker import. For machines that reach Debian's archive
# but no container image registry. Does nothing if the image exists (FORCE=1 rebuilds it).
set -euo pipefail
TAG="${BASE_IMAGE:-coopsearch-base:bookworm}"
MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
if [[ -z "${FORCE:-}" ]] && docker image inspect "$TAG" >/dev/null 2>&1; then
    echo "$TAG exists"
    exit 0
fi
command -v debootstrap >/dev/null || { echo "base-image: debootstrap is missing (apt-get install debootstrap)" >&2; exit 2; }
root="$(mktemp -d /tmp/coopsearch-base.XXXXXX)"
trap 'rm -rf "$root"' EXIT
debootstrap --variant=minbase --include=python3,python3-venv bookworm "$root" "$MIRROR" >/dev/null
# Nothing of the build machine's apt state or caches goes into the image.
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
tar -C "$root" -c . | docker import \
    --change 'ENV LANG=C.UTF-8 PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["/bin/bash"]' \
    --message "Debian bookworm minbase with python3 (debootstrap)" - "$TAG" >/dev/null
echo "built $TAG"
