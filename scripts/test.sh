#!/usr/bin/env bash
# The project's test command (README; CI runs exactly this through .ci/run).
# Runs set-up if needed, then ruff, mypy and pytest over all packages and tests/.
# Exits non-zero on any failure; "no tests collected" is a failure too.
# Extra arguments go to pytest (e.g. scripts/test.sh -k bag -x).
set -euo pipefail
. "$(dirname "$0")/_env.sh"
cd "$RBT_ROOT"

bash "$RBT_ROOT/scripts/setup.sh"
rbt_activate

status=0
echo "[test] ruff"
ruff check src tests benchmarks scripts conftest.py || status=1
echo "[test] mypy"
mypy src/rbt_common/rbt_common src/rbt_bag/rbt_bag src/rbt_sim_plant/rbt_sim_plant src/rbt_estimator/rbt_estimator \
  src/rbt_driver/rbt_driver src/rbt_tools/rbt_tools || status=1

echo "[test] pytest (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery $ROS_AUTOMATIC_DISCOVERY_RANGE)"
set +e
python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "[test] ERROR: pytest collected no tests" >&2
  status=1
elif [ "$rc" -ne 0 ]; then
  status=1
fi
if [ "$status" -ne 0 ]; then
  echo "[test] FAILED" >&2
else
  echo "[test] all checks passed"
fi
exit "$status"
