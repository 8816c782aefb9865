#!/usr/bin/env bash
# build-ardupilot.sh [--jobs N] SOURCE_DIR
#
# Builds ArduCopter SITL (waf --board sitl, target copter: build/sitl/bin/arducopter) from a
# prepared ArduPilot tree (deploy/sitl/prepare-sources.sh, or a recursive clone) and installs
# the binary and the default parameter files a SITL hexa boots with (Tools/autotest/
# default_params/copter.parm, copter-hexa.parm) into $CF_FIRMWARE_DIR/ardupilot (default
# ~/.cache/contractflight/ardupilot). Run it from a run folder (eeprom.bin, logs/ go there):
#   $CF_FIRMWARE_DIR/ardupilot/arducopter --model hexa --speedup 1 -I3 --wipe \
#     --defaults $CF_FIRMWARE_DIR/ardupilot/copter.parm,$CF_FIRMWARE_DIR/ardupilot/copter-hexa.parm
# waf is told not to update submodules (prepare-sources.sh makes plain clones, not registered
# submodules). The Python build tools live in their own venv, $CF_FIRMWARE_DIR/venv-ardupilot-build.
set -euo pipefail

JOBS=2
if [[ ${1:-} == --jobs ]]; then JOBS=$2; shift 2; fi
[[ $# -eq 1 ]] || { echo "usage: $0 [--jobs N] SOURCE_DIR" >&2; exit 2; }
SRC=$(realpath "$1")
FW=${CF_FIRMWARE_DIR:-$HOME/.cache/contractflight}
DEST=$FW/ardupilot VENV=$FW/venv-ardupilot-build
PARAMS=$SRC/Tools/autotest/default_params
log() { echo "build-ardupilot: $*" >&2; }
[[ -x $SRC/waf && -d $SRC/ArduCopter ]] || { log "$SRC is not an ArduPilot tree (no waf, ArduCopter/)"; exit 1; }
for m in waf mavlink/pymavlink DroneCAN/DSDL DroneCAN/dronecan_dsdlc DroneCAN/pydronecan DroneCAN/libcanard littlefs lwip; do
  # littlefs and lwip are needed too: without them the build stops (at once / after ~15 min).
  [[ -n $(ls -A "$SRC/modules/$m" 2>/dev/null) ]] || { log "modules/$m is empty: prepare the tree first"; exit 1; }
done

# 1. The Python build venv (versions of the build that worked; README.md, "Python").
if [[ ! -x $VENV/bin/python ]] || ! "$VENV/bin/python" -c 'import em, pexpect, dronecan, pymavlink, lxml' 2>/dev/null; then
  log "creating $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet empy==3.3.4 pexpect==4.9.0 future==1.0.0 dronecan==1.0.27 \
    pymavlink==2.4.50 lxml==6.2.1
fi
export PATH=$VENV/bin:$PATH

# 2. Configure and build.
cd "$SRC"
start=$(date +%s)
./waf configure --board sitl --no-submodule-update
./waf copter -j"$JOBS"
log "built in $(( $(date +%s) - start )) s"

# 3. Install the binary and its default parameter files.
rm -rf "$DEST.new"; mkdir -p "$DEST.new"
cp build/sitl/bin/arducopter "$PARAMS/copter.parm" "$PARAMS/copter-hexa.parm" "$DEST.new/"
{ echo "source: $SRC"
  echo "commit: $(git rev-parse HEAD 2>/dev/null || echo unknown)"
  echo "built: $(date -u +%FT%TZ)"
} > "$DEST.new/BUILD-INFO"
rm -rf "$DEST"; mv "$DEST.new" "$DEST"
log "installed $DEST/arducopter ($(du -h "$DEST/arducopter" | cut -f1)); export CF_ARDUPILOT_SITL=$DEST/arducopter"
