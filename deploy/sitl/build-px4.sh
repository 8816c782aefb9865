#!/usr/bin/env bash
# build-px4.sh [--offline-board=auto|yes|no] [--jobs N] SOURCE_DIR
#
# Builds PX4 SITL (make px4_sitl_default: the px4 binary; SIH, PX4's own physics, is part of it)
# from a prepared PX4-Autopilot tree (deploy/sitl/prepare-sources.sh, or a recursive clone) and
# installs what the binary needs to run -- the build's bin/ (px4 and its px4-* command links)
# and etc/ (the init scripts and airframes) -- into $CF_FIRMWARE_DIR/px4 (default
# ~/.cache/contractflight/px4). Run it:  PX4_SIM_MODEL=sihsim_quadx PX4_SIMULATOR=sihsim \
#   $CF_FIRMWARE_DIR/px4/bin/px4 -d $CF_FIRMWARE_DIR/px4/etc -w RUN_DIR
#
# --offline-board (default auto) switches off the two board modules an offline snapshot cannot
# build, by editing boards/px4/sitl/default.px4board (README.md, "PX4 board config"):
#   CONFIG_MODULES_GYRO_FFT=n        when its CMSIS table src/modules/gyro_fft/.../arm_common_tables.c
#                                    is absent (a blob the mirror leaves out)
#   CONFIG_MODULES_UXRCE_DDS_CLIENT=n when Micro-XRCE-DDS-Client is not checked out (its superbuild
#                                    also git-clones eProsima Micro-CDR from github.com at build time)
# auto applies each line only when its condition holds; yes applies both; no neither.
# A normal recursive clone with network access needs neither line.
# The Python build tools live in their own venv, $CF_FIRMWARE_DIR/venv-px4-build.
set -euo pipefail

OFFLINE_BOARD=auto JOBS=2
while [[ $# -gt 1 ]]; do
  case $1 in
    --offline-board=*) OFFLINE_BOARD=${1#*=} ;;
    --jobs) JOBS=$2; shift ;;
    *) break ;;
  esac
  shift
done
[[ $# -eq 1 ]] || { echo "usage: $0 [--offline-board=auto|yes|no] [--jobs N] SOURCE_DIR" >&2; exit 2; }
SRC=$(realpath "$1")
FW=${CF_FIRMWARE_DIR:-$HOME/.cache/contractflight}
DEST=$FW/px4 VENV=$FW/venv-px4-build
BOARD=$SRC/boards/px4/sitl/default.px4board
log() { echo "build-px4: $*" >&2; }
[[ -f $BOARD ]] || { log "$SRC is not a PX4-Autopilot tree (no $BOARD)"; exit 1; }

# 1. The Python build venv (versions of the build that worked; README.md, "Python").
if [[ ! -x $VENV/bin/python ]] || ! "$VENV/bin/python" -c 'import em, jinja2, kconfiglib, genmsg' 2>/dev/null; then
  log "creating $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet jinja2==3.1.6 pyyaml==6.0.5 empy==3.3.4 pyros-genmsg==0.5.8 \
    packaging==26.4 kconfiglib==14.1.0 jsonschema==4.26.0 future==1.0.0 numpy==2.4.6 toml==0.10.2 \
    pyserial==3.5 lxml==6.2.1
fi

# 2. The offline board edits (see the header).
disable_module() {  # disable_module CONFIG_NAME REASON
  if grep -q "^$1=y" "$BOARD"; then
    sed -i "s/^$1=y/$1=n/" "$BOARD"; log "board: $1=n ($2)"
  fi
}
cmsis=$SRC/src/modules/gyro_fft/CMSIS_5/CMSIS/DSP/Source/CommonTables/arm_common_tables.c
xrce=$SRC/src/modules/uxrce_dds_client/Micro-XRCE-DDS-Client/CMakeLists.txt
case $OFFLINE_BOARD in
  yes) disable_module CONFIG_MODULES_GYRO_FFT "forced"; disable_module CONFIG_MODULES_UXRCE_DDS_CLIENT "forced" ;;
  auto) [[ -f $cmsis ]] || disable_module CONFIG_MODULES_GYRO_FFT "missing blob ${cmsis#"$SRC"/}"
        [[ -f $xrce ]] || disable_module CONFIG_MODULES_UXRCE_DDS_CLIENT "Micro-XRCE-DDS-Client not checked out" ;;
  no) ;;
  *) log "--offline-board must be auto, yes or no"; exit 2 ;;
esac

# 3. The build. The submodules are plain clones (or already updated): the build must not touch them.
export PATH=$VENV/bin:$PATH GIT_SUBMODULES_ARE_EVIL=1
start=$(date +%s)
make -C "$SRC" px4_sitl_default -j"$JOBS"
log "built in $(( $(date +%s) - start )) s"

# 4. Install bin/ and etc/ (the px4-* links are relative to px4, so they move with it).
B=$SRC/build/px4_sitl_default
rm -rf "$DEST.new"; mkdir -p "$DEST.new"
cp -a "$B/bin" "$B/etc" "$DEST.new/"
{ echo "source: $SRC"
  echo "commit: $(git -C "$SRC" rev-parse HEAD 2>/dev/null || echo unknown)"
  echo "board edits: $(git -C "$SRC" diff --no-color -U0 -- boards/px4/sitl/default.px4board | grep '^[-+]CONFIG' | tr '\n' ' ')"
  echo "built: $(date -u +%FT%TZ)"
} > "$DEST.new/BUILD-INFO"
rm -rf "$DEST"; mv "$DEST.new" "$DEST"
log "installed $DEST/bin/px4 ($(du -h "$DEST/bin/px4" | cut -f1)); export CF_PX4_SITL=$DEST"
