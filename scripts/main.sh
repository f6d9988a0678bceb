#!/usr/bin/env bash
# The main job: fly the CEA 2012 benchmark mission on the embedded emulator and write its report.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
mkdir -p out
REPORT=out/cea2012-report.json
status=0
groundstation fly cea2012 --backend sim --report "$REPORT" --log out/cea2012-flight.mcap "$@" || status=$?
# The last line says where the result is, whatever the flight's outcome (exit 1: a failsafe landed it).
if [ -f "$REPORT" ]; then
  echo "report: $REPORT (exit $status)"
else
  echo "no report written (exit $status)" >&2
fi
exit "$status"
