#!/usr/bin/env bash
# Builds the image, runs S1 with docker-compose (one container per process), checks that every
# robot arrived with no collision, and tears everything down; then runs it again at wall-clock
# pace and cuts one agent's container off the network mid-run (docker network disconnect /
# connect), for 3 s (within Zenoh's 10 s lease: the others wait for it) and then for 15 s (past
# the lease: it is given up for gone and taken back when the network heals): each run must
# still complete with every robot home and no collision. The fleet is secure (mutual TLS and
# access control, certificates made here for the test): during a wall-clock run, containers
# without a certificate try to join, over TLS and over plain TCP, and must be refused while the
# fleet completes. Last, the router topology (deploy/docker-compose.router.yml): the agents on
# two networks joined only through a zenohd container, in lockstep and then at wall-clock pace
# with the router cut off the second network for 3 s. Exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "$0")/.."
project=claimnav-test
compose=(docker-compose -f deploy/docker-compose.yml -p "$project")
CLAIMNAV_CERTS=$(mktemp -d)/certs
export CLAIMNAV_CERTS
routed=(docker-compose -f deploy/docker-compose.router.yml -p claimnav-router-test)
cleanup() {
  "${compose[@]}" down -v --remove-orphans >/dev/null 2>&1 || true
  "${routed[@]}" down -v --remove-orphans >/dev/null 2>&1 || true
}
trap 'cleanup; rm -rf "$(dirname "$CLAIMNAV_CERTS")"' EXIT
deploy/build-image.sh
target/release/claimnav certs --out "$CLAIMNAV_CERTS" --fleet compose --robots 3
cleanup
"${compose[@]}" up -d
sim=$("${compose[@]}" ps -q sim)
code=$(timeout 300 docker wait "$sim") || { echo "compose-test: the sim did not finish in 300 s"; "${compose[@]}" logs --no-color | tail -40; exit 1; }
out=$(docker logs "$sim" 2>/dev/null)
if [ "$code" != 0 ]; then
  echo "compose-test: the sim exited with $code"; "${compose[@]}" logs --no-color | tail -40; exit 1
fi
# Every other container ends by itself once the sim announces the end.
for service in coordinator agent-0 agent-1 agent-2; do
  id=$("${compose[@]}" ps -q "$service")
  c=$(timeout 30 docker wait "$id") || { echo "compose-test: $service did not stop"; exit 1; }
  [ "$c" = 0 ] || { echo "compose-test: $service exited with $c"; docker logs "$id" | tail -20; exit 1; }
done
printf '%s\n' "$out" | python3 deploy/check_outcome.py

# Containers without a certificate try to join a running secure fleet: each must fail (no
# setup from the coordinator, no task list), and the fleet must complete as if they were not.
echo "compose-test: intruders without a certificate, at wall-clock pace"
cleanup
CLAIMNAV_REALTIME=true "${compose[@]}" up -d
sim=$("${compose[@]}" ps -q sim)
network="${project}_default"
sleep 3
# An intruder must be refused by the fleet: its own command runs, and times out unanswered.
intrude() {
  local out
  if out=$(docker run --rm --network "$network" claimnav:local "$@" 2>&1); then
    echo "compose-test: an intruder without a certificate got in: $*"; return 1
  fi
  printf '%s\n' "$out" | grep -qE "answer(ed)? .*within" || {
    echo "compose-test: an intruder failed for another reason than no answer: $*"; printf '%s\n' "$out" | tail -3; return 1; }
}
pids=()
for how in "tls/coordinator:7447" "tcp/coordinator:7447"; do
  intrude agent --id 1 --connect "$how" --fleet compose --patience-s 5 & pids+=("$!")
  intrude task list --connect "$how" --fleet compose --wait-s 5 & pids+=("$!")
done
for p in "${pids[@]}"; do wait "$p" || exit 1; done
echo "compose-test: 4 intruders refused (agent and task client, over TLS and plain TCP)"
code=$(timeout 300 docker wait "$sim") || { echo "compose-test: the run with intruders did not finish"; "${compose[@]}" logs --no-color | tail -40; exit 1; }
[ "$code" = 0 ] || { echo "compose-test: the sim exited with $code"; "${compose[@]}" logs --no-color | tail -40; exit 1; }
docker logs "$sim" 2>/dev/null | python3 deploy/check_outcome.py --never-gone

partition() {
  local cut_s=$1 expect=$2
  echo "compose-test: partition: agent-1 cut off the network for $cut_s s, at wall-clock pace"
  cleanup
  CLAIMNAV_REALTIME=true "${compose[@]}" up -d
  local sim agent network code
  sim=$("${compose[@]}" ps -q sim)
  agent=$("${compose[@]}" ps -q agent-1)
  network="${project}_default"
  sleep 5
  docker network disconnect "$network" "$agent"
  sleep "$cut_s"
  docker network connect "$network" "$agent"
  code=$(timeout 300 docker wait "$sim") || { echo "compose-test: the partitioned run did not finish"; "${compose[@]}" logs --no-color | tail -40; exit 1; }
  [ "$code" = 0 ] || { echo "compose-test: the sim exited with $code"; "${compose[@]}" logs --no-color | tail -40; exit 1; }
  "${compose[@]}" logs --no-color | grep -E "is gone|is back" || true
  docker logs "$sim" 2>/dev/null | python3 deploy/check_outcome.py $expect
}
partition 3 --never-gone
partition 15 "--gone-and-back 1"

# The router topology: every process a client of one zenohd container; site-b's agents reach
# the coordinator and the sim on site-a through the router alone.
echo "compose-test: through a Zenoh router, the agents on two networks"
docker run --rm --entrypoint /zenohd claimnav:local --version >/dev/null 2>&1 || {
  echo "compose-test: the image has no /zenohd (put zenohd on the PATH before deploy/build-image.sh: cargo install zenohd --version 1.10.2 --locked)"; exit 1; }
routed_run() {
  local cut_s=$1 sim code router
  cleanup
  "${routed[@]}" up -d
  sim=$("${routed[@]}" ps -q sim)
  if [ "$cut_s" -gt 0 ]; then
    router=$("${routed[@]}" ps -q router)
    sleep 5
    echo "compose-test: the router cut off site-b for $cut_s s"
    docker network disconnect claimnav-router-test_site-b "$router"
    sleep "$cut_s"
    docker network connect claimnav-router-test_site-b "$router"
  fi
  code=$(timeout 300 docker wait "$sim") || { echo "compose-test: the routed run did not finish"; "${routed[@]}" logs --no-color | tail -40; exit 1; }
  [ "$code" = 0 ] || { echo "compose-test: the routed sim exited with $code"; "${routed[@]}" logs --no-color | tail -40; exit 1; }
  for service in coordinator agent-0 agent-1 agent-2; do
    id=$("${routed[@]}" ps -q "$service")
    c=$(timeout 30 docker wait "$id") || { echo "compose-test: $service did not stop"; exit 1; }
    [ "$c" = 0 ] || { echo "compose-test: $service exited with $c"; docker logs "$id" | tail -20; exit 1; }
  done
  # The two sites share no network: site-b's agents had no other way to the coordinator.
  for service in agent-1 agent-2; do
    nets=$(docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{end}}' "$("${routed[@]}" ps -q "$service")")
    [ "$nets" = "claimnav-router-test_site-b " ] || { echo "compose-test: $service is on networks $nets, not site-b alone"; exit 1; }
  done
  docker logs "$sim" 2>/dev/null | python3 deploy/check_outcome.py --never-gone $felt
}
felt= routed_run 0
CLAIMNAV_REALTIME=true felt=--felt routed_run 3
