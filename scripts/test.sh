#!/usr/bin/env bash
# The test suite: first every test but the real-time ones, one worker process per core, each test
# file on one worker (its module fixtures built once); then the `realtime` tests (ROS nodes,
# watchdogs, recorders: tests/conftest.py lists their files) in one process, with nothing beside
# them. Arguments go to both runs, e.g. `bash scripts/test.sh -x -k ros` or `bash scripts/test.sh tests/test_ros2.py`
# (without paths, pytest takes testpaths from pyproject.toml: tests/).
set -uo pipefail
cd "$(dirname "$0")/.."
python=.venv/bin/python
status=0
"$python" -m pytest -n auto --dist loadfile -m "not realtime" "$@" || status=$?
[ "$status" -eq 5 ] && status=0 # 5: nothing selected (e.g. -k naming only real-time tests)
"$python" -m pytest -m realtime "$@"
realtime=$?
[ "$realtime" -eq 5 ] && realtime=0
[ "$status" -ne 0 ] && exit "$status"
exit "$realtime"
