#!/usr/bin/env bash
# Schemathesis (from PyPI, in a venv this script makes) against the OpenAPI document the real
# binary serves, on loopback, with a real admin token (auth stays on), bounded in examples and
# time. Exits non-zero on any failed check.
#
#   .ci/schemathesis.sh path/to/motor-phm
#
# Environment: SCHEMATHESIS_CHECKS (comma-separated; default: every check, see below),
# SCHEMATHESIS_EXCLUDE (checks to skip; default none: the 2026-12-18 runs of every check, seeds
# 1 and 2, 13,654 and 15,049 cases, found no failure), SCHEMATHESIS_MAX_EXAMPLES (per operation, default 30),
# SCHEMATHESIS_MAX_TIME (s, default 180),
# SCHEMATHESIS_SEED (default 1), SCHEMATHESIS_VENV (default target/schemathesis-venv),
# SCHEMATHESIS_REPORT_DIR (default target/schemathesis-report).
set -euo pipefail
cd "$(dirname "$0")/.."

bin="${1:?usage: .ci/schemathesis.sh path/to/motor-phm}"
bin="$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"
[ -x "$bin" ] || { echo "not an executable: $bin" >&2; exit 1; }

# Every check, none excluded: the document states every status a route answers (the common
# 400/401/403/408/413/429/500 from `http::openapi`), unsigned integers with their real range,
# ids, patterns and ranges as the server enforces them, and typed bodies everywhere.
# Two refinements of positive_data_acceptance are in the config written below, with why.
# (`--checks` on the command line would override the per-operation settings of the config, so
# the default "every check" is the config's `[checks] enabled = true`.)
checks="${SCHEMATHESIS_CHECKS-}"
exclude="${SCHEMATHESIS_EXCLUDE-}"
max_examples="${SCHEMATHESIS_MAX_EXAMPLES:-30}"
max_time="${SCHEMATHESIS_MAX_TIME:-180}"
seed="${SCHEMATHESIS_SEED:-1}"
venv="${SCHEMATHESIS_VENV:-$PWD/target/schemathesis-venv}"
report_dir="${SCHEMATHESIS_REPORT_DIR:-$PWD/target/schemathesis-report}"
version="4.32.5"

if [ ! -x "$venv/bin/schemathesis" ] || ! "$venv/bin/schemathesis" --version | grep -q "$version"; then
  echo "installing schemathesis $version into $venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check "schemathesis==$version"
fi
"$venv/bin/schemathesis" --version

work="$(mktemp -d)"
server_pid=""
cleanup() {
  if [ -n "$server_pid" ]; then
    kill "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT

db="sqlite://$work/phm.db"
# A real token: the server keeps authentication on (the first start then prints nothing).
token="$("$bin" token create --database-url "$db" --tenant default --role admin --label schemathesis | grep -o 'mphm_[0-9]*_[0-9a-f]*' | head -n 1)"
[ -n "$token" ] || { echo "token create printed no token" >&2; exit 1; }

# Port 0 for both listeners: the kernel picks free ports and the server logs them. (Probing a
# random port by connecting to it raced: on 2026-12-22 CI's probe found nothing listening on a
# port that was some other connection's local port, and the gRPC bind failed.)
NO_COLOR=1 "$bin" serve --http-addr "127.0.0.1:0" --grpc-addr "127.0.0.1:0" \
  --database-url "$db" --rate-limit-per-second 0 --job-timeout-secs 60 \
  >"$work/server.log" 2>&1 &
server_pid=$!
http_addr=""
for _ in $(seq 1 150); do
  http_addr="$(grep -m 1 'motor-phm serving' "$work/server.log" | sed 's/\x1b\[[0-9;]*m//g' | grep -o 'http_addr=[0-9.]*:[0-9]*' | cut -d= -f2 || true)"
  [ -n "$http_addr" ] && break
  kill -0 "$server_pid" 2>/dev/null || break
  sleep 0.2
done
[ -n "$http_addr" ] || { echo "the server did not log its address:" >&2; cat "$work/server.log" >&2; exit 1; }
base="http://$http_addr"
"$bin" healthcheck --http-addr "$http_addr" >/dev/null || { cat "$work/server.log" >&2; exit 1; }

# Something to find: a motor (id 1), so that generated ids sometimes exist.
"$venv/bin/python" - "$base" "$token" <<'PY'
import sys, urllib.request
base, token = sys.argv[1], sys.argv[2]
req = urllib.request.Request(base + "/v1/motors", data=open("tests/data/case3_motor.json", "rb").read(),
                             headers={"Authorization": "Bearer " + token, "Content-Type": "application/json"})
assert urllib.request.urlopen(req).status == 201
PY

mkdir -p "$report_dir"
# positive_data_acceptance ("a request the schema allows gets 2xx"), refined in two ways:
# - 422 counts as accepted: it is this API's `infeasible` kind, an answer about the state of
#   the resource (no cycles, no prognosis, too few flights yet), never about the request,
#   whose validation errors are 400; every route that can answer it documents it.
# - The check is off for the operations whose validity has a rule across fields or on the
#   stored resource, which a JSON schema cannot state (each answers 400 naming the field):
#   the motor document (health_parameters name parameters of `model`; duration/dt samples
#   under the configured limit; the estimate time within the cycle), a cycle upload (the
#   samples must fit the motor's own cycle: dt, count), the vehicle document (the healthy
#   rotor must reach the hover speed at max_voltage), a flight upload (every channel the same
#   length, at least 2 samples), both maintenance plans (window <= horizon), a system (k <=
#   members, members distinct), what-if (`replace` names the motor's own health parameters)
#   the RUL lists (`after` pages the summary view only), and the estimates list and RUL history
#   (`until` must be later than `since`). Every other check, negative data
#   rejection included, still runs on them.
cat >"$work/schemathesis.toml" <<'TOML'
[checks]
enabled = true

[checks.positive_data_acceptance]
expected-statuses = ["2xx", "3xx", "401", "403", "404", "409", "422", "429", "5xx"]

[[operations]]
include-name = [
  "POST /v1/motors",
  "POST /v1/motors/{motor_id}/cycles",
  "POST /v1/vehicles",
  "POST /v1/vehicles/{vehicle_id}/flights",
  "POST /v1/fleets/{fleet_id}/maintenance-plan",
  "POST /v1/systems/maintenance-plan",
  "POST /v1/systems",
  "POST /v1/motors/{motor_id}/what-if",
  "GET /v1/rul",
  "GET /v1/fleets/{fleet_id}/rul",
  "GET /v1/motors/{motor_id}/estimates",
  "GET /v1/motors/{motor_id}/rul/history",
]
checks.positive_data_acceptance.enabled = false
TOML
status=0
# One worker: with two (threads), CPython 3.11's ast module state is shared between them and
# hypothesis's lambda-source parsing raised "AST constructor recursion depth mismatch" (a
# runtime error of the tool, not a finding) in CI on 2026-12-17.
# From the report directory: schemathesis keeps its example database in the working directory.
(cd "$report_dir" && "$venv/bin/schemathesis" --config-file "$work/schemathesis.toml" run "$base/v1/openapi.json" \
  ${checks:+--checks "$checks"} \
  ${exclude:+--exclude-checks "$exclude"} \
  --max-examples "$max_examples" \
  --max-time "$max_time" \
  --seed "$seed" \
  --workers 1 \
  --request-timeout 30 \
  --header "Authorization: Bearer $token" \
  --suppress-health-check all \
  --warnings off \
  --report junit --report-dir "$report_dir") \
  || status=$?

# A panic or an internal error the checks could miss (e.g. in a background task).
if grep -Ei 'panicked|internal error' "$work/server.log" >"$work/problems.log"; then
  echo "the server log has panics or internal errors:" >&2
  head -n 40 "$work/problems.log" >&2
  status=1
fi
exit "$status"
