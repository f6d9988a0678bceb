#!/usr/bin/env bash
# The main job: fly the CEA 2012 benchmark mission on the embedded emulator and write its report.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
mkdir -p out
exec groundstation fly cea2012 --backend sim \
  --report out/cea2012-report.json --log out/cea2012-flight.mcap "$@"
