#!/usr/bin/env bash
# Fault test of the compose stack (deploy/compose.yaml) with 3 workers collecting in real time.
# In one run it injects, in this order, while collection goes on:
#   1. a worker container killed mid-episode (docker kill): its operators must be reassigned;
#      it is started again afterwards (as a restart policy would), and delivers its spool;
#   2. the archiver container restarted (docker restart);
#   3. the archiver cut off the network for 30 s (docker network disconnect, then connect):
#      collection must go on meanwhile and everything must arrive after the reconnect;
#   4. the coordinator restarted (docker restart): its sessions and counts must survive
#      (`corral status --json` before and after);
# then waits for the plan to complete and reads the dataset out of its volume. It prints, per
# phase, the episodes the workers finished (spooled) and how many of them the dataset holds:
# lost and duplicated must be 0, the plan must be complete, and the coordinator's count must
# equal the dataset's. Exit status 0 only then.
#
#   deploy/build-images.sh && deploy/fault-test.sh
#
# Needs the image corral:latest (CORRAL_IMAGE), docker-compose and python3. Uses a compose
# project of its own (removed with its volumes on exit); logs and the status snapshots are kept
# in target/fault-test/.
set -euo pipefail
export LC_ALL=C

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
compose_file="$repo/deploy/compose.yaml"
plan_file="$repo/deploy/compose/fault-plan.toml"
out="$repo/target/fault-test"
project="corral-fault-$(date +%s)-$$"
cut_off_s=30
started_at=$SECONDS

export CORRAL_IMAGE="${CORRAL_IMAGE:-corral:latest}"
export CORRAL_COMPOSE_CONFIG="fault-test.toml"
# Random host ports: the test must not collide with a stack already running on this host.
export CORRAL_ROUTER_PORT=0 CORRAL_DASHBOARD_PORT=0 CORRAL_GATEWAY_PORT=0

say() { printf '[fault-test %3ds] %s\n' "$((SECONDS - started_at))" "$*" >&2; }
die() { printf '[fault-test %3ds] FAILED: %s\n' "$((SECONDS - started_at))" "$*" >&2; exit 1; }

dc() { docker-compose -p "$project" -f "$compose_file" "$@"; }
now() { date -u +%Y-%m-%dT%H:%M:%S.%6NZ; }

command -v docker >/dev/null || die "docker not found"
command -v docker-compose >/dev/null || die "docker-compose not found"
command -v python3 >/dev/null || die "python3 not found (it reads the JSON and prints the table)"
docker info >/dev/null 2>&1 || die "the Docker engine does not answer (docker info failed)"
docker image inspect "$CORRAL_IMAGE" >/dev/null 2>&1 ||
  die "image $CORRAL_IMAGE not found: run deploy/build-images.sh first"

rm -rf "$out"
mkdir -p "$out/logs"

cleanup() {
  local rc=$?
  set +e
  if [ -n "$(dc ps -q 2>/dev/null)" ]; then
    for c in $(dc ps -q 2>/dev/null); do
      name="$(docker inspect -f '{{.Name}}' "$c" 2>/dev/null | sed 's|^/||')"
      docker logs --timestamps "$c" >"$out/logs/${name:-$c}.log" 2>&1
    done
  fi
  dc down -v --remove-orphans >"$out/logs/down.log" 2>&1 ||
    say "warning: 'docker-compose -p $project down -v' failed; see $out/logs/down.log"
  if [ "$rc" -ne 0 ]; then
    say "logs of every container are in ${out#"$repo"/}/logs/"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# Polls "$@" once a second until it succeeds; fails the test with $2 after $1 seconds.
wait_until() {
  local limit="$1" what="$2"
  shift 2
  local deadline=$((SECONDS + limit))
  until "$@" >/dev/null 2>&1; do
    [ "$SECONDS" -lt "$deadline" ] || die "$what: not within ${limit} s"
    sleep 1
  done
}

is_healthy() { [ "$(docker inspect -f '{{.State.Health.Status}}' "$1" 2>/dev/null)" = "healthy" ]; }
is_running() { [ "$(docker inspect -f '{{.State.Running}}' "$1" 2>/dev/null)" = "true" ]; }

one() {
  local id
  id="$(dc ps -q "$1")"
  if [ -z "$id" ] || [ "$(wc -l <<<"$id")" -ne 1 ]; then
    die "expected one container of service $1, got: ${id:-none}"
  fi
  printf '%s\n' "$id"
}

# The coordinator's status, asked from inside the router's container (which never restarts).
status_json() {
  docker exec "$router" /usr/local/bin/corral status --json --timeout-s 5 --connect tcp/127.0.0.1:7447
}

# `<timestamp> <episode id>` of every episode a worker spooled (finished and made durable).
spooled() {
  local w
  for w in "${workers[@]}"; do
    docker logs "$w" 2>&1 | sed -n 's/^\([^ ]*\) .*episode spooled episode=\([^ ]*\).*/\1 \2/p'
  done
}

# Episode ids the archiver wrote into the dataset (once per write, across its restarts).
written() {
  docker logs "$archiver" 2>&1 |
    sed -n 's/^[^ ]* *[A-Z]* committed\( in quarantine\)\{0,1\} episode=\([^ ]*\).*/\2/p'
}

written_more_than() { [ "$(written | wc -l)" -gt "$1" ]; }

# Whether every episode spooled so far has been written by the archiver.
all_delivered() {
  local missing
  missing="$(comm -23 <(spooled | awk '{print $2}' | sort -u) <(written | sort -u) | wc -l)"
  [ "$missing" -eq 0 ]
}

plan_complete() {
  status_json | python3 -c 'import json,sys; sys.exit(0 if json.load(sys.stdin)["plan_complete"] else 1)'
}

# Episodes the coordinator counted, from a status snapshot (a file, or stdin).
counted_in() {
  python3 -c 'import json,sys; print(sum(r["committed"] for r in json.load(open(sys.argv[1]))["plan"]))' "${1:-/dev/stdin}"
}

committed_count() { status_json | counted_in; }

still_collecting() {
  if plan_complete; then
    die "the plan completed before fault '$1' could be injected: raise the targets of ${plan_file#"$repo"/}"
  fi
}

phases="$out/phases.tsv"
phase() { printf '%s\t%s\n' "$(now)" "$1" >>"$phases"; }

target="$(sed -n 's/^target *= *\([0-9]*\).*/\1/p' "$plan_file" | awk '{s += $1} END {print s + 0}')"
[ "$target" -gt 0 ] || die "no target found in $plan_file"
say "compose project $project: router, coordinator, 3 workers, archiver, bots; plan of $target episodes in real time"
dc up -d --scale worker=3 >"$out/logs/up.log" 2>&1 || { cat "$out/logs/up.log" >&2; die "docker-compose up failed"; }

router="$(one router)"
coordinator="$(one coordinator)"
archiver="$(one archiver)"
bots="$(one bots)"
mapfile -t workers < <(dc ps -q worker)
[ "${#workers[@]}" -eq 3 ] || die "expected 3 worker containers, got ${#workers[@]}"
network="$(docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}}{{"\n"}}{{end}}' "$archiver" | head -n 1)"
[ -n "$network" ] || die "cannot tell the archiver's network"
for c in "$router" "$coordinator" "$archiver" "${workers[@]}"; do
  wait_until 90 "container $(docker inspect -f '{{.Name}}' "$c") healthy" is_healthy "$c"
done
phase "no fault (start)"
wait_until 120 "first episodes committed" written_more_than 2
say "collecting: $(written | wc -l) episodes committed so far"

# 1. A worker killed mid-episode: one that has a session open (real-time episodes last seconds).
still_collecting "worker killed"
victim=""
for w in "${workers[@]}"; do
  logs="$(docker logs "$w" 2>&1)"
  opened="$(grep -c 'session open' <<<"$logs" || true)"
  closed="$(grep -c 'session closed' <<<"$logs" || true)"
  if [ "$opened" -gt "$closed" ]; then victim="$w"; break; fi
done
[ -n "$victim" ] || die "no worker has a session open to kill"
# A worker's id is its container's host name.
victim_id="$(docker inspect -f '{{.Config.Hostname}}' "$victim")"
phase "worker killed mid-episode"
kill_at="$(date -u +%s)"
docker kill "$victim" >/dev/null
say "fault 1: killed worker $victim_id (docker kill) with a session open"
wait_until 30 "the coordinator noticing the dead worker's open sessions" \
  bash -c "docker logs --since $kill_at '$coordinator' 2>&1 | grep -q 'worker left with sessions open'"
wait_until 60 "an operator following its session to another worker" \
  bash -c "docker logs --since $kill_at '$bots' 2>&1 | grep -q 'reassigned'"
say "fault 1: the coordinator reassigned the worker's sessions; the operators followed them"
docker start "$victim" >/dev/null
wait_until 60 "the killed worker back (same container, same id, same spool)" is_healthy "$victim"

# 2. The archiver restarted.
still_collecting "archiver restarted"
phase "archiver restarted"
before="$(written | wc -l)"
docker restart --time 20 "$archiver" >/dev/null
wait_until 60 "the archiver healthy after its restart" is_healthy "$archiver"
wait_until 60 "commits after the archiver's restart" written_more_than "$before"
say "fault 2: archiver restarted; commits resumed ($(written | wc -l) written so far)"

# 3. The archiver cut off the network for 30 s.
still_collecting "archiver cut off"
phase "archiver cut off ${cut_off_s} s"
spooled_before="$(spooled | wc -l)"
docker network disconnect "$network" "$archiver"
say "fault 3: archiver disconnected from $network for ${cut_off_s} s"
sleep "$cut_off_s"
spooled_during=$(($(spooled | wc -l) - spooled_before))
docker network connect --alias archiver "$network" "$archiver"
[ "$spooled_during" -gt 0 ] || die "no episode finished while the archiver was cut off: collection stopped"
say "fault 3: reconnected; $spooled_during episodes finished while the archiver was away"
wait_until 120 "every episode spooled during the cut delivered after the reconnect" all_delivered
say "fault 3: everything spooled meanwhile is committed"

# 4. The coordinator restarted: sessions and counts survive.
still_collecting "coordinator restarted"
phase "coordinator restarted"
status_json >"$out/status-before-restart.json"
docker restart --time 20 "$coordinator" >/dev/null
wait_until 60 "the coordinator healthy after its restart" is_healthy "$coordinator"
status_json >"$out/status-after-restart.json"
say "fault 4: coordinator restarted; $(counted_in "$out/status-before-restart.json") episodes counted before, $(counted_in "$out/status-after-restart.json") after"

# The plan completes; every spooled episode arrives; the stack stops cleanly.
wait_until 360 "the plan completing (the bots exit when it is met)" bash -c "! docker inspect -f '{{.State.Running}}' '$bots' | grep -q true"
bots_rc="$(docker inspect -f '{{.State.ExitCode}}' "$bots")"
[ "$bots_rc" -eq 0 ] || die "the bots exited with status $bots_rc (see their log)"
wait_until 60 "every spooled episode delivered" all_delivered
status_json >"$out/status-final.json"
say "plan met: $(committed_count) episodes counted; stopping the stack"
dc stop --timeout 30 >"$out/logs/stop.log" 2>&1 || die "docker-compose stop failed"

spooled >"$out/spooled.txt"
written >"$out/written.txt"
dataset="${project}_dataset"
docker run --rm -v "$dataset:/data:ro" "$CORRAL_IMAGE" dataset info --json /data >"$out/info.json" ||
  die "corral dataset info failed on the dataset volume"
validate_rc=0
docker run --rm -v "$dataset:/data:ro" "$CORRAL_IMAGE" dataset validate --json /data >"$out/validate.json" || validate_rc=$?
docker logs "$coordinator" >"$out/logs/coordinator.log" 2>&1
for w in "${workers[@]}"; do docker logs "$w" 2>&1; done >"$out/logs/workers.log"

python3 - "$out" "$target" "$validate_rc" "$victim_id" "$spooled_during" <<'EOF'
import json, re, sys
from collections import Counter

out, target, validate_rc, victim, during = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
phases = [line.rstrip("\n").split("\t") for line in open(f"{out}/phases.tsv")]
spooled = [line.split() for line in open(f"{out}/spooled.txt") if line.strip()]
written = Counter(line.strip() for line in open(f"{out}/written.txt") if line.strip())
info = json.load(open(f"{out}/info.json"))
results = json.load(open(f"{out}/validate.json"))["results"]
in_dataset = Counter(r["episode_id"] for r in results)
stored_copies = sum(s["episodes"] for s in info["shards"])
problems = []

def phase_of(ts):
    name = phases[0][1]
    for start, n in phases:
        if ts >= start:
            name = n
    return name

first_seen = {}
for ts, eid in spooled:
    first_seen.setdefault(eid, ts)
rows = []
for _, name in phases:
    ids = [e for e, ts in first_seen.items() if phase_of(ts) == name]
    committed = sum(1 for e in ids if e in in_dataset)
    dups = sum(max(written[e], in_dataset[e]) - 1 for e in ids if e in in_dataset)
    rows.append((name, len(ids), committed, len(ids) - committed, dups))

lost_total = sum(1 for e in first_seen if e not in in_dataset)
dup_total = max(stored_copies - info["episodes"], sum(max(c, 1) - 1 for c in written.values()))
passed = info["passed"]
rows.append((f"total (plan target {target})", target, info["episodes"], lost_total, dup_total))

head = ("fault injected", "episodes expected", "committed", "lost", "duplicated")
widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
def row(cells):
    first = f" {cells[0]:<{widths[0]}} "
    rest = [f" {c:>{n}} " for c, n in zip(cells[1:], widths[1:])]
    return "|" + "|".join([first] + rest) + "|"
print(row(head))
print("|" + "-" * (widths[0] + 2) + "|" + "|".join("-" * (n + 1) + ":" for n in widths[1:]) + "|")
for r in rows:
    print(row(r))
print()
print("Per phase, 'episodes expected' are the episodes the workers finished and spooled in it;")
print("the episodes running on the killed worker were aborted and never counted, by design.")

final = json.load(open(f"{out}/status-final.json"))
before = json.load(open(f"{out}/status-before-restart.json"))
after = json.load(open(f"{out}/status-after-restart.json"))
counted = sum(r["committed"] for r in final["plan"])
print(f"plan complete: {final['plan_complete']}; coordinator counted {counted}; dataset holds "
      f"{info['episodes']} episodes ({passed} passed the gate, {info['quarantined']} quarantined) "
      f"in {len(info['shards'])} shard(s), {stored_copies} stored copies")
coord = open(f"{out}/logs/coordinator.log").read()
m = re.findall(r"worker left with sessions open; reassigning them worker=(\S+) sessions=(\d+)", coord)
m = m or re.findall(r"worker=(\S+) sessions=(\d+) worker left with sessions open", coord)
aborted = sum(int(n) for wid, n in m if wid == victim)
print(f"worker {victim} killed with {aborted} session(s) open: reassigned; "
      f"{during} episodes finished while the archiver was cut off")
b = {(r["task_id"], r["embodiment"]): r["committed"] for r in before["plan"]}
a = {(r["task_id"], r["embodiment"]): r["committed"] for r in after["plan"]}
print("coordinator restart: counts before " + ", ".join(f"{k[0]} {v}" for k, v in sorted(b.items()))
      + "; after " + ", ".join(f"{k[0]} {v}" for k, v in sorted(a.items())))

if not final["plan_complete"]:
    problems.append("the plan did not complete")
if lost_total:
    problems.append(f"{lost_total} spooled episode(s) missing from the dataset")
if dup_total:
    problems.append(f"{dup_total} duplicated episode(s)")
if counted != passed:
    problems.append(f"the coordinator counted {counted} but the dataset holds {passed} counted episodes")
if passed < target:
    problems.append(f"only {passed} counted episodes for a target of {target}")
if any(a.get(k, 0) < v for k, v in b.items()) or set(a) != set(b):
    problems.append("counts went down across the coordinator's restart")
sessions_before = {o["operator_id"]: o["session_id"] for o in before["operators"] if o.get("session_id")}
workers_log = open(f"{out}/logs/workers.log").read()
for op, sid in sessions_before.items():
    still = any(o["operator_id"] == op and o.get("session_id") == sid for o in after["operators"])
    closed = f"session closed session={sid} " in workers_log
    if not still and not closed:
        problems.append(f"session {sid} of {op} was lost across the coordinator's restart")
print("coordinator restart: sessions open before: " + (", ".join(f"{o} {s}" for o, s in sorted(sessions_before.items())) or "none")
      + "; each still open after or closed by its worker")
if validate_rc != 0:
    failed = [r["episode_id"] for r in results if not r["passed"]]
    print(f"note: `corral dataset validate` flags {len(failed)} episode(s) (kept in quarantine, not counted): {', '.join(failed[:5])}")
if problems:
    print("FAILED: " + "; ".join(problems))
    sys.exit(1)
print("ok: 0 lost, 0 duplicated, plan complete")
EOF
say "done in $((SECONDS - started_at)) s"
