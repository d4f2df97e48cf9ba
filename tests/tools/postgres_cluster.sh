#!/bin/bash
# A private PostgreSQL cluster for one test run (ctest fixture `postgres`): initdb into a fresh temporary directory,
# listening on 127.0.0.1 and a free port only (its unix socket in that directory, never /var/run/postgresql),
# trust authentication for its one superuser `skilltest` (nothing but this machine's loopback can reach it), fsync
# and synchronous_commit at their defaults. As root, initdb and pg_ctl run as the `postgres` user (PostgreSQL
# refuses to run as root).
#   postgres_cluster.sh start DSN_FILE   writes the connection string to DSN_FILE (the data directory to DSN_FILE.dir)
#   postgres_cluster.sh pause DSN_FILE   stops it at once (as a crash), keeping its data
#   postgres_cluster.sh resume DSN_FILE  starts it again on the same port
#   postgres_cluster.sh stop DSN_FILE    stops the cluster and removes its directory and both files
set -euo pipefail
action=${1:?start or stop}
dsn_file=${2:?the file to write the connection string to}

bindir=""
for candidate in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
  if [ -x "$candidate/initdb" ]; then bindir=$candidate; break; fi
done
if [ -z "$bindir" ] && command -v initdb >/dev/null; then bindir=$(dirname "$(command -v initdb)"); fi

as_owner=()
if [ "$(id -u)" = 0 ]; then as_owner=(runuser -u postgres --); fi

case "$action" in
  start)
    if [ -z "$bindir" ]; then
      echo "postgres_cluster.sh: no initdb found (install the Debian package postgresql: deploy/setup.sh)" >&2
      exit 1
    fi
    if [ -f "$dsn_file.dir" ]; then "$0" stop "$dsn_file" || true; fi
    dir=$(mktemp -d /tmp/skill-test-postgres-XXXXXX)
    chmod 700 "$dir"
    if [ "$(id -u)" = 0 ]; then chown postgres: "$dir"; fi
    echo "$dir" >"$dsn_file.dir"
    "${as_owner[@]}" "$bindir/initdb" -D "$dir/data" -U skilltest --auth=trust -E UTF8 --locale=C.UTF-8 \
      >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; exit 1; }
    port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    # Kept for `resume` (the same port: the clients' connection strings stay valid).
    echo "-c listen_addresses=127.0.0.1 -c port=$port -c unix_socket_directories=$dir -c max_connections=300" \
      >"$dir/options"
    "${as_owner[@]}" "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 -o "$(cat "$dir/options")" \
      start >/dev/null || { cat "$dir/server.log" >&2; exit 1; }
    echo "host=127.0.0.1 port=$port user=skilltest dbname=postgres" >"$dsn_file"
    echo "PostgreSQL $("$bindir/postgres" --version | awk '{print $3}') test cluster on 127.0.0.1:$port in $dir"
    ;;
  pause)
    # The database away (an outage, as a crash: no shutdown checkpoint), its data kept for `resume`.
    dir=$(cat "$dsn_file.dir")
    "${as_owner[@]}" "$bindir/pg_ctl" -D "$dir/data" -m immediate -w -t 30 stop >/dev/null
    ;;
  resume)
    dir=$(cat "$dsn_file.dir")
    "${as_owner[@]}" "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 -o "$(cat "$dir/options")" \
      start >/dev/null || { cat "$dir/server.log" >&2; exit 1; }
    ;;
  stop)
    [ -f "$dsn_file.dir" ] || exit 0
    dir=$(cat "$dsn_file.dir")
    if [ -n "$bindir" ] && [ -d "$dir/data" ]; then
      # immediate: the cluster is removed next, so its shutdown checkpoint (~30 s of fsyncs here) is wasted work.
      "${as_owner[@]}" "$bindir/pg_ctl" -D "$dir/data" -m immediate -w -t 30 stop >/dev/null || true
    fi
    case "$dir" in /tmp/skill-test-postgres-*) rm -rf "$dir" ;; esac
    rm -f "$dsn_file" "$dsn_file.dir"
    ;;
  *) echo "postgres_cluster.sh: unknown action '$action'" >&2; exit 2 ;;
esac
