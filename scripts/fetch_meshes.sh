#!/usr/bin/env bash
# Fetches real meshes from Debian's packages (apt-get download + dpkg-deb -x, no root needed)
# into a cache folder outside git.
#   default set: closed, manifold meshes of libcgal-demo, for `rpf data gen fracture`;
#   --set pairs: 48 distinct objects for `rpf data gen pairs` (registration scans need no closed
#     mesh): 40 of libcgal-demo, 4 of gmsh-doc, 4 of assimp-testmodels, into DIR/pairs/.
#     Left out on purpose: shapes with a rotational or mirror symmetry that makes a pose
#     ambiguous (spheres, cubes, cylinders, tori, knots, gears, rotors, turbines, spools), copies
#     of one object (bear_bis, elephant-with-holes, refined_elephant, anchor, fandisk_large,
#     Wuson in four formats, ...), height fields and patches, meshes of a few faces, and cheese and
#     polygon_mesh, whose views cover about 20 % and 54 % of their surface (the edges of the range).
# usage: scripts/fetch_meshes.sh [--dest DIR] [--all] [--set pairs] [NAME ...]  (NAME: mesh stem)
# DIR defaults to $RPF_MESH_CACHE or ${XDG_CACHE_HOME:-$HOME/.cache}/rpf-cl/meshes. Prints the
# folder that holds the meshes (DIR, or DIR/pairs with --set pairs).
set -euo pipefail
DEST="${RPF_MESH_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rpf-cl/meshes}"
ALL=0
SET=fracture
NAMES=()
while [ $# -gt 0 ]; do
  case "$1" in
    --dest) DEST="$2"; shift 2 ;;
    --all) ALL=1; shift ;;
    --set) SET="$2"; shift 2 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) NAMES+=("$1"); shift ;;
  esac
done
case "$SET" in fracture|pairs) ;; *) echo "error: --set must be fracture or pairs (got '$SET')" >&2; exit 2 ;; esac

mkdir -p "$DEST"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

# deb PACKAGE: the cached .deb of PACKAGE (downloaded once), unpacked into $WORK/PACKAGE
deb() {
  local pkg="$1" f
  f=$(ls "$DEST"/"$pkg"_*.deb 2>/dev/null | head -n1 || true)
  if [ -z "$f" ]; then
    echo "downloading $pkg ..." >&2
    (cd "$WORK" && apt-get download "$pkg" >&2)
    mv "$WORK"/"$pkg"_*.deb "$DEST"/
    f=$(ls "$DEST"/"$pkg"_*.deb | head -n1)
  fi
  dpkg-deb -x "$f" "$WORK/$pkg"
}
# put SRC NAME: copy SRC to OUT/NAME atomically (temp file + rename)
put() { cp "$1" "$OUT/.$2.tmp" && mv "$OUT/.$2.tmp" "$OUT/$2"; }

deb libcgal-demo
DATA="$(find "$WORK/libcgal-demo" -name data.tar.gz | head -n1)"
[ -n "$DATA" ] || { echo "error: data.tar.gz not found in libcgal-demo" >&2; exit 1; }

if [ "$SET" = pairs ]; then
  OUT="$DEST/pairs"
  mkdir -p "$OUT"
  CGAL=(ChineseDragon-10kv anchor_dense armadillo b9_mesh bear blade blobby boeing bones bull bunny00
        cactus camel couplingdown cow dino diplodocus dragknob elephant elk fandisk femur hand
        handle head helmet homer joint lion lion-head man mannequin-devil mask_cone mech-holes-shark
        nefertiti oblong part pig retinal triceratops)
  PATTERNS=()
  for n in "${CGAL[@]}"; do PATTERNS+=("data/meshes/$n.off"); done
  tar -xzf "$DATA" -C "$WORK" "${PATTERNS[@]}"
  for n in "${CGAL[@]}"; do put "$WORK/data/meshes/$n.off" "$n.off"; done
  deb gmsh-doc
  G="$WORK/gmsh-doc/usr/share/doc/gmsh-doc"
  for f in doc/gmsh/demos/api/aneurysm_data.stl doc/gmsh/demos/api/object.stl doc/gmsh/tutorial/t13_data.stl \
           converters/stl_to_cartesian/lever.stl; do
    zcat "$G/$f.gz" > "$WORK/$(basename "$f")"
    put "$WORK/$(basename "$f")" "$(basename "$f")"
  done
  deb assimp-testmodels
  A="$(find "$WORK/assimp-testmodels" -type d -name models | head -n1)"
  put "$A/OFF/Wuson.off" Wuson.off
  put "$A/OBJ/spider.obj" spider.obj
  put "$A/OBJ/regr01.obj" regr01.obj
  put "$A/STL/3DSMaxExport.STL" 3DSMaxExport.stl
  n=$(ls "$OUT" | wc -l)
  echo "fetched $n meshes into $OUT" >&2
  echo "$OUT"
  exit 0
fi

# Default selection: closed, manifold meshes of varied shape (checked with `rpf data gen fracture`).
[ ${#NAMES[@]} -eq 0 ] && NAMES=(armadillo elephant bunny00 camel dino bull eight knot1 hand homer)
OUT="$DEST"
if [ "$ALL" -eq 1 ]; then
  tar -xzf "$DATA" -C "$WORK" --wildcards 'data/meshes/*.off'
else
  PATTERNS=()
  for n in "${NAMES[@]}"; do PATTERNS+=("data/meshes/$n.off"); done
  tar -xzf "$DATA" -C "$WORK" "${PATTERNS[@]}" || { echo "error: some names are not in the package" >&2; exit 1; }
fi
n=0
for f in "$WORK"/data/meshes/*.off; do
  put "$f" "$(basename "$f")"
  n=$((n + 1))
done
echo "fetched $n meshes into $DEST" >&2
echo "$DEST"
