# Sourced by .ci/run: a throwaway PostgreSQL cluster for the tests.
#
# Installs Debian's `postgresql` when no server binaries are present (apt-get update once),
# initialises a cluster in a temporary directory (as the `postgres` user when run as root:
# initdb refuses root), starts it on a free 127.0.0.1 port (no other address, Unix socket in
# the temp dir; MOTOR_PHM_PG_OPTS adds server options after the defaults, which it may override,
# e.g. "-c fsync=on -c synchronous_commit=on -c full_page_writes=on" for stock durability),
# exports MOTOR_PHM_TEST_POSTGRES (an admin URL: the test harness creates one
# database per test from it), and stops and deletes the cluster when the shell exits.

# A port below the kernel's ephemeral range (so that no outgoing connection takes it as its
# local port later) that nothing holds now: binding it succeeds. (Probing by connecting raced:
# a port that was some connection's local port looked free and the bind failed, CI 2026-12-22.)
pg_free_port() {
  python3 - <<'PY'
import random, socket
lo = int(open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[0])
for _ in range(200):
    p = random.randrange(10000, max(lo, 10001))
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", p))
    except OSError:
        continue
    finally:
        s.close()
    print(p)
    break
else:
    raise SystemExit("no free port")
PY
}

start_postgres() {
  local bin
  bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)
  if [ -z "$bin" ] || [ ! -x "$bin/initdb" ]; then
    echo "PostgreSQL is not installed: installing Debian's postgresql package"
    local sudo=""
    [ "$(id -u)" = 0 ] || sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq postgresql >/dev/null
    bin=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n 1)
  fi
  PG_DIR=$(mktemp -d /tmp/motor-phm-pg.XXXXXX)
  local as=()
  if [ "$(id -u)" = 0 ]; then
    chown postgres: "$PG_DIR"
    as=(runuser -u postgres --)
  fi
  PG_CTL=("${as[@]}" "$bin/pg_ctl")
  "${as[@]}" "$bin/initdb" --pgdata="$PG_DIR/data" --username=postgres --auth=trust \
    --encoding=UTF8 --no-sync >"$PG_DIR/initdb.log" 2>&1 \
    || { cat "$PG_DIR/initdb.log" >&2; return 1; }
  local port
  port=$(pg_free_port)
  "${PG_CTL[@]}" --pgdata="$PG_DIR/data" --log="$PG_DIR/server.log" --wait --timeout=60 \
    -o "-c listen_addresses=127.0.0.1 -c port=$port -c unix_socket_directories=$PG_DIR \
        -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=300 \
        ${MOTOR_PHM_PG_OPTS:-}" \
    start >/dev/null || { cat "$PG_DIR/server.log" >&2; return 1; }
  trap stop_postgres EXIT
  export MOTOR_PHM_TEST_POSTGRES="postgres://postgres@127.0.0.1:$port/postgres"
  echo "PostgreSQL $("$bin/postgres" --version | awk '{print $3}') on 127.0.0.1:$port (data in $PG_DIR)"
}

stop_postgres() {
  if [ -n "${PG_DIR:-}" ] && [ -d "$PG_DIR/data" ]; then
    "${PG_CTL[@]}" --pgdata="$PG_DIR/data" --mode=immediate stop >/dev/null 2>&1 || true
    rm -rf "$PG_DIR"
  fi
}
