#!/usr/bin/env bash
# Fetches real watertight meshes from Debian's libcgal-demo package (apt-get download +
# dpkg-deb -x, no root needed) into a cache folder outside git, for `rpf data gen fracture`.
# usage: scripts/fetch_meshes.sh [--dest DIR] [--all] [NAME ...]   (NAME: mesh stem, e.g. armadillo)
# DIR defaults to $RPF_MESH_CACHE or ${XDG_CACHE_HOME:-$HOME/.cache}/rpf-cl/meshes. Prints DIR.
set -euo pipefail
DEST="${RPF_MESH_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rpf-cl/meshes}"
ALL=0
NAMES=()
while [ $# -gt 0 ]; do
  case "$1" in
    --dest) DEST="$2"; shift 2 ;;
    --all) ALL=1; shift ;;
    -h|--help) sed -n '2,5p' "$0"; exit 0 ;;
    *) NAMES+=("$1"); shift ;;
  esac
done
# Default selection: closed, manifold meshes of varied shape (checked with `rpf data gen fracture`).
[ ${#NAMES[@]} -eq 0 ] && NAMES=(armadillo elephant bunny00 camel dino bull eight knot1 hand homer)

mkdir -p "$DEST"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
DEB=("$DEST"/libcgal-demo_*.deb)
if [ ! -f "${DEB[0]}" ]; then
  echo "downloading libcgal-demo (about 24 MB) ..." >&2
  (cd "$WORK" && apt-get download libcgal-demo >&2)
  mv "$WORK"/libcgal-demo_*.deb "$DEST"/
  DEB=("$DEST"/libcgal-demo_*.deb)
fi
dpkg-deb -x "${DEB[0]}" "$WORK/x"
DATA="$(find "$WORK/x" -name data.tar.gz | head -n1)"
[ -n "$DATA" ] || { echo "error: data.tar.gz not found in ${DEB[0]}" >&2; exit 1; }
if [ "$ALL" -eq 1 ]; then
  tar -xzf "$DATA" -C "$WORK" --wildcards 'data/meshes/*.off'
else
  PATTERNS=()
  for n in "${NAMES[@]}"; do PATTERNS+=("data/meshes/$n.off"); done
  tar -xzf "$DATA" -C "$WORK" "${PATTERNS[@]}" || { echo "error: some names are not in the package" >&2; exit 1; }
fi
n=0
for f in "$WORK"/data/meshes/*.off; do
  cp "$f" "$DEST/.$(basename "$f").tmp" && mv "$DEST/.$(basename "$f").tmp" "$DEST/$(basename "$f")"
  n=$((n + 1))
done
echo "fetched $n meshes into $DEST" >&2
echo "$DEST"
