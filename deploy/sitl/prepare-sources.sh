#!/usr/bin/env bash
# prepare-sources.sh MIRROR_ROOT DEST [px4|ardupilot|all]
#
# The OFFLINE path to the firmware source trees (deploy/sitl/README.md, "Sources"): checks out
# PX4 and/or ArduPilot, and the submodules SITL needs, from bare git mirrors laid out as
# MIRROR_ROOT/<owner>+<name>/repo (or MIRROR_ROOT/<owner>+<name> being the git dir itself).
#   DEST/px4        PX4-Autopilot at $PX4_COMMIT  (+ mavlink, pymavlink, libevents, GPS drivers, heatshrink)
#   DEST/ardupilot  ArduPilot at $ARDUPILOT_COMMIT (+ waf, mavlink, pymavlink, DroneCAN x4, littlefs, lwip)
# Each submodule is checked out at the commit its superproject pins (read from the gitlink), as a
# plain clone (not registered as a git submodule: the builds are told not to update submodules).
# Mirrors that leave out large blobs are handled with a non-cone sparse checkout that excludes
# exactly the missing files ("unable to read sha1 file" otherwise); none of them is used by SITL.
#
# With network access you do not need this script: a normal recursive clone works instead, e.g.
#   git clone --recursive https://github.com/PX4/PX4-Autopilot.git ~/src/px4
#   git clone --recursive https://github.com/ArduPilot/ardupilot.git ~/src/ardupilot
set -euo pipefail

PX4_REPO=${PX4_REPO:-nguyentri+PX4-Autopilot}            # full-history fork; branch main = upstream PX4 main
PX4_COMMIT=${PX4_COMMIT:-752ecd3d1baddf7fa01da6bd424fc71e2bcc2f6f}        # 24 Jul 2025
ARDUPILOT_REPO=${ARDUPILOT_REPO:-blitzy-public-samples+ardupilot-blitzy}  # full-history fork of ArduPilot
ARDUPILOT_COMMIT=${ARDUPILOT_COMMIT:-90700977c553d2dfd95a305acf1c3e098e4d9477}  # master, 2 May 2025

# path in the tree | mirror (<owner>+<name>)   -- the commit comes from the superproject's gitlink
PX4_MODULES=(
  "src/modules/mavlink/mavlink|mavlink+mavlink"
  "src/modules/mavlink/mavlink/pymavlink|ArduPilot+pymavlink"
  "src/lib/events/libevents|mavlink+libevents"
  "src/drivers/gps/devices|PX4+PX4-GPSDrivers"
  "src/lib/heatshrink/heatshrink|PX4+heatshrink"
)
ARDUPILOT_MODULES=(
  "modules/waf|ArduPilot+waf"
  "modules/mavlink|ArduPilot+mavlink"
  "modules/mavlink/pymavlink|ArduPilot+pymavlink"
  "modules/DroneCAN/DSDL|dronecan+DSDL"
  "modules/DroneCAN/dronecan_dsdlc|dronecan+dronecan_dsdlc"
  "modules/DroneCAN/pydronecan|dronecan+pydronecan"
  "modules/DroneCAN/libcanard|dronecan+libcanard"
  "modules/littlefs|ArduPilot+littlefs"
  "modules/lwip|ArduPilot+lwip"
)

die() { echo "prepare-sources: $*" >&2; exit 1; }
log() { echo "prepare-sources: $*" >&2; }

mirror_dir() {  # mirror_dir NAME -> the bare git dir of that mirror
  local m=$MIRROR_ROOT/$1
  if [[ -d $m/repo ]]; then echo "$m/repo"; elif [[ -d $m/objects ]]; then echo "$m"; else die "no mirror $m"; fi
}

# sparse_checkout DIR COMMIT: check COMMIT out in the clone DIR, leaving out the blobs the mirror lacks.
sparse_checkout() {
  local dir=$1 commit=$2 tree missing n
  tree=$(mktemp) missing=$(mktemp)
  git -C "$dir" ls-tree -r "$commit" | awk -F'\t' '{split($1, a, " "); if (a[2] == "blob") print a[3] "\t" $2}' > "$tree"
  cut -f1 "$tree" | git -C "$dir" cat-file --batch-check | awk '$2 == "missing" {print $1}' > "$missing"
  n=$(wc -l < "$missing")
  if (( n > 0 )); then
    log "$dir: $n blob(s) missing in the mirror, left out by sparse checkout:"
    git -C "$dir" sparse-checkout init --no-cone
    # Sparse patterns: keep everything, then one negative, anchored pattern per missing file
    # (gitignore syntax: escape the pattern characters \ * ? [ ! # and leading/trailing spaces).
    awk -F'\t' 'NR == FNR {miss[$1] = 1; next} ($1 in miss) {print $2}' "$missing" "$tree" > "$missing.paths"
    sed 's/^/  /' "$missing.paths" >&2
    { echo '/*'; sed -e 's/[][\\*?!#]/\\&/g' -e 's|^|!/|' "$missing.paths"; } \
      > "$(git -C "$dir" rev-parse --absolute-git-dir)/info/sparse-checkout"
  fi
  # With a sparse file, git still tries to read the excluded blobs and prints "invalid object"
  # errors for them; the checkout itself succeeds, which the rev-parse below checks.
  git -C "$dir" checkout -q -f --detach "$commit" 2>/dev/null || true
  [[ $(git -C "$dir" rev-parse HEAD) == $(git -C "$dir" rev-parse "$commit^{commit}") ]] || die "$dir: checkout of $commit failed"
  rm -f "$tree" "$missing" "$missing.paths"
}

# clone_at MIRROR DIR COMMIT: a plain (non-submodule) clone of MIRROR at DIR, checked out at COMMIT.
clone_at() {
  local mirror=$1 dir=$2 commit=$3
  if [[ -d $dir/.git ]]; then
    log "$dir: already cloned, checking out $commit"
  else
    git clone -q --no-checkout "$mirror" "$dir"
  fi
  sparse_checkout "$dir" "$commit"
}

# pinned SUPER_DIR PATH_IN_SUPER -> the commit the superproject's gitlink pins at that path.
pinned() { git -C "$1" ls-tree HEAD "$2" | awk '$2 == "commit" {print $3}'; }

# prepare TOP_DIR TOP_MIRROR TOP_COMMIT MODULES...: the top tree, then each module at its pinned commit.
prepare() {
  local top=$1 top_mirror=$2 top_commit=$3; shift 3
  clone_at "$(mirror_dir "$top_mirror")" "$top" "$top_commit"
  local entry path name mirror parent rel commit
  for entry in "$@"; do
    path=${entry%%|*} name=${entry##*|}
    mirror=$(mirror_dir "$name")
    # The pinning superproject is the longest listed module path enclosing this one
    # (pymavlink is pinned by mavlink), else the top tree.
    local sup="" e p
    for e in "$@"; do
      p=${e%%|*}
      [[ $path == "$p"/* && ${#p} -gt ${#sup} ]] && sup=$p
    done
    if [[ -n $sup ]]; then parent=$top/$sup rel=${path#"$sup"/}; else parent=$top rel=$path; fi
    commit=$(pinned "$parent" "$rel")
    [[ -n $commit ]] || die "$parent has no gitlink at $rel"
    if ! git --git-dir="$mirror" cat-file -e "$commit^{commit}" 2>/dev/null; then
      # ArduPilot's lwip pin (143a6a5c...) is not in the snapshot; its head builds SITL fine.
      local head; head=$(git --git-dir="$mirror" rev-parse HEAD)
      log "WARNING: $path: pinned $commit is not in $name; using the mirror's head $head"
      commit=$head
    fi
    log "$path <- $name @ $commit"
    clone_at "$mirror" "$top/$path" "$commit"
  done
}

[[ $# -ge 2 ]] || die "usage: $0 MIRROR_ROOT DEST [px4|ardupilot|all]"
MIRROR_ROOT=$(realpath "$1"); DEST=$2; WHICH=${3:-all}
mkdir -p "$DEST"; DEST=$(realpath "$DEST")
case $WHICH in
  px4|all) prepare "$DEST/px4" "$PX4_REPO" "$PX4_COMMIT" "${PX4_MODULES[@]}" ;;&
  ardupilot|all) prepare "$DEST/ardupilot" "$ARDUPILOT_REPO" "$ARDUPILOT_COMMIT" "${ARDUPILOT_MODULES[@]}" ;;
  px4) ;;
  *) die "unknown firmware '$WHICH' (px4, ardupilot or all)" ;;
esac
log "done: $DEST"
