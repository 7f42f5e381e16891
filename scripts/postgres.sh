#!/usr/bin/env bash
# Install (Debian's package) and start a local PostgreSQL server for the tests that run many `bil tune` workers on
# one Optuna study; prints the SQLAlchemy URL. Needs root (CI and these machines run as root).
set -euo pipefail
exec 3>&1 1>&2  # everything but the URL goes to stderr
if ! ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1; then
  log=$(mktemp)
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; } \
    </dev/null >"$log" 2>&1 3>&- || { cat "$log"; exit 1; }
fi
version=$(ls /usr/lib/postgresql | sort -n | tail -1)
if ! pg_lsclusters -h 2>/dev/null | grep -q "^$version main"; then
  pg_createcluster "$version" main </dev/null >/dev/null 3>&-
fi
# The server daemonises: it must hold none of the caller's pipes (fd 3 is `$(postgres.sh)`'s), or the caller never
# sees EOF and waits forever. apt's post-install may start it too, hence the same redirections above.
pg_ctlcluster "$version" main start </dev/null >/dev/null 2>&1 3>&- || true
port=$(pg_lsclusters -h | awk -v v="$version" '$1 == v && $2 == "main" {print $3}')  # 5432 unless taken
for _ in $(seq 30); do pg_isready -q -p "$port" && break; sleep 1; done
pg_isready -q -p "$port" || { echo "PostgreSQL $version did not start on port $port"; exit 1; }
su postgres -c "psql -p $port -qtAc \"SELECT 1 FROM pg_roles WHERE rolname='bil'\"" | grep -q 1 || \
  su postgres -c "psql -p $port -qc \"CREATE USER bil WITH PASSWORD 'bil'\""
su postgres -c "psql -p $port -qtAc \"SELECT 1 FROM pg_database WHERE datname='bil'\"" | grep -q 1 || \
  su postgres -c "psql -p $port -qc \"CREATE DATABASE bil OWNER bil\""
echo "postgresql+psycopg2://bil:bil@localhost:$port/bil" >&3
