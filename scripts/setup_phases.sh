# Sourced by scripts/setup.sh (and test/test_setup.py): the terminal gets one line per phase
# with its time; the phase's own output (pip's, colcon's) goes to the log, whose end is shown
# when the phase fails. Uses: setup_log (the log file), quiet (1 = no notes of skipped work).

say() { echo "[setup] $*" >&2; }
note() { [ "${quiet:-0}" = 1 ] || say "$@"; }
die() { echo "[setup] ERROR: $*" >&2; exit 1; }
phase() {  # phase NAME COMMAND...: run a phase quietly, report its time, show the log on failure
  local name=$1 started=$SECONDS status=0
  shift
  mkdir -p "$(dirname "$setup_log")"
  say "$name ..."
  echo "==== $(date -u +%FT%TZ) $name: $*" >> "$setup_log"
  "$@" >> "$setup_log" 2>&1 || status=$?
  if [ "$status" -ne 0 ]; then
    echo "[setup] $name FAILED after $((SECONDS - started)) s; the end of $setup_log:" >&2
    tail -n 40 "$setup_log" >&2
    return "$status"
  fi
  say "$name: done in $((SECONDS - started)) s"
}
