#!/usr/bin/env bash
# A station's network link cut for 10 s while it uploads (DDS domain 145).
# The station runs in a network namespace of its own, joined to this one by a veth pair
# (10.231.N.1 here, 10.231.N.2 there) throttled to 20 Mbit/s so that an upload takes a
# while; the coordinator and a reference-backend server run here. Once a segment is sealed
# and not yet acknowledged, the veth is set down for 10 s, then up again. The station keeps
# recording into its spool meanwhile. After healing, and a SIGTERM that drains the spool,
# every segment the station sealed is stored exactly once (one file each, the ledger's
# frame count equal to the frames in the files) and the station's spool is empty.
# Needs root (ip netns); exits 77 (skipped) without it.
# Usage: check_link_cut.sh HILUMI WORKDIR
set -u
bin=$1
work=$2
if [ "$(id -u)" != 0 ] || ! ip netns add "hilumi-probe-$$" 2>/dev/null; then
  echo "SKIP: needs root and ip netns"
  exit 77
fi
ip netns del "hilumi-probe-$$"
rm -rf "$work" && mkdir -p "$work"
failed=0
ns="hilumi-cut-$$"
n=$(( $$ % 200 + 20 ))
here_if="hc$$h"
there_if="hc$$n"
here=10.231.$n.1
there=10.231.$n.2
cleanup() {
  kill -9 $(jobs -p) 2>/dev/null
  ip netns pids "$ns" 2>/dev/null | xargs -r kill -9 2>/dev/null
  ip link del "$here_if" 2>/dev/null
  ip netns del "$ns" 2>/dev/null
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*"
  for f in "$work"/*.log; do echo "== $f"; tail -30 "$f"; done
  exit 1
}
ip link add "$here_if" type veth peer name "$there_if" || fail "cannot make a veth pair"
ip link set "$there_if" netns "$ns" 2>/dev/null || { ip netns add "$ns" && ip link set "$there_if" netns "$ns"; } ||
  fail "cannot move the veth into $ns"
ip addr add "$here/24" dev "$here_if" && ip link set "$here_if" up || fail "cannot set up $here_if"
ip netns exec "$ns" ip addr add "$there/24" dev "$there_if" &&
  ip netns exec "$ns" ip link set "$there_if" up && ip netns exec "$ns" ip link set lo up ||
  fail "cannot set up $there_if in $ns"
ip netns exec "$ns" tc qdisc add dev "$there_if" root tbf rate 20mbit burst 64kbit latency 500ms ||
  fail "cannot throttle $there_if"

d=(--domain 145)
here_dds=(--interface "$here" --peer "$here" --peer "$there")
there_dds=(--interface "$there" --peer "$there" --peer "$here")

# Models for the reference server.
"$bin" sim demos --count 12 --seed 3 --out "$work/d0" > /dev/null 2>&1 || fail "sim demos"
"$bin" train-reference advantage --data "$work/d0" --out "$work/adv.hlm" --steps 300 \
  > /dev/null 2>&1 || fail "train advantage"
"$bin" train-reference policy --data "$work/d0" --advantage "$work/adv.hlm" \
  --out "$work/pol.hlm" > /dev/null 2>&1 || fail "train policy"

"$bin" serve --backend reference --server-id ref-cut --policy-model "$work/pol.hlm" \
  --policy-version pol0 --advantage-model "$work/adv.hlm" --advantage-version adv0 \
  "${d[@]}" "${here_dds[@]}" > "$work/serve.log" 2>&1 &
echo "cut-token-0123456789" > "$work/token"
cat > "$work/coordinator.yaml" <<YAML
coordinator:
  tick_ms: 100
  admin_token_file: $work/token
sites:
  - {name: a}
stations:
  - {id: a/sim-000, site: a}
YAML
"$bin" coordinator --config "$work/coordinator.yaml" --db "$work/ledger.db" --data "$work/data" \
  "${d[@]}" "${here_dds[@]}" > "$work/coordinator.log" 2>&1 &
for _ in $(seq 1 100); do grep -q '^coordinator ' "$work/coordinator.log" && break; sleep 0.05; done
export HILUMI_ADMIN_TOKEN=cut-token-0123456789
admin=("$bin" admin "${d[@]}" "${here_dds[@]}")
"${admin[@]}" round plan --task stack --budget 100000 --sites a --order parallel --tau-p 0.05 \
  --tau-a 0.227 --policy-version pol0 --advantage-version adv0 --lease-frames 60 \
  > "$work/plan.txt" 2>&1 || fail "round plan: $(cat "$work/plan.txt")"
"${admin[@]}" round start 1 > /dev/null 2>&1 || fail "round start"

ip netns exec "$ns" "$bin" station --sim --count 1 --sites a --stream policy --ood-share 1 \
  --spool "$work/spool" --fps 30 --log-every-s 1 "${d[@]}" "${there_dds[@]}" \
  > "$work/station.log" 2>&1 &
station=$!
spool="$work/spool/a-sim-000"

# Wait for a sealed segment that is not acknowledged yet: an upload in progress.
sealed_dir=""
for _ in $(seq 1 1200); do
  sealed_dir=$(find "$spool" -mindepth 2 -maxdepth 2 -name sealed.json 2>/dev/null | head -1)
  [ -n "$sealed_dir" ] && break
  sleep 0.05
done
[ -n "$sealed_dir" ] || fail "no segment sealed within 60 s"
ip link set "$here_if" down || fail "cannot cut the link"
# The cut came mid-upload: that segment is still in the spool, not acknowledged.
[ -f "$sealed_dir" ] || fail "$(dirname "$sealed_dir") was acknowledged before the link was cut"
echo "link down at $(date +%T.%N) while $(dirname "$sealed_dir") uploads"
sleep 10
ip link set "$here_if" up || fail "cannot heal the link"
echo "link up at $(date +%T.%N)"
# Everything sealed so far must arrive, and one more segment after it; give it 60 s, then stop
# the station (which drains the rest).
for _ in $(seq 1 600); do
  [ -z "$(find "$spool" -mindepth 2 -maxdepth 2 -name sealed.json 2>/dev/null)" ] &&
    [ "$(grep -c '^event a/sim-000: sealed ' "$work/station.log")" -ge 2 ] && break
  sleep 0.1
done
[ -z "$(find "$spool" -mindepth 2 -maxdepth 2 -name sealed.json)" ] ||
  fail "segments still waiting 60 s after healing: $(ls "$spool")"
kill -TERM "$station"
wait "$station" || fail "station exited $? on SIGTERM"
grep -q 'left in the spool 0 ' "$work/station.log" || fail "station left segments in its spool"

# Every sealed segment is stored once.
sealed_ids=$(sed -n 's/^event a\/sim-000: sealed \([^:]*\): \([0-9]*\) frames.*/\1 \2/p' \
  "$work/station.log")
count=$(wc -l <<<"$sealed_ids")
[ "$count" -ge 2 ] || fail "only $count segments sealed"
store="$work/data/rounds/1/policy/a"
files=$(ls "$store" | grep -c '^episode_.*\.hdf5$')
[ "$files" -eq "$count" ] || fail "$count segments sealed, $files files stored"
while read -r id frames; do
  # a/sim-000/<episode>/<start> -> episode_a-sim-000-<episode>-f<start>.hdf5
  ep=$(awk -F/ '{print $1 "-" $2 "-" $3 "-f" $4}' <<<"$id")
  [ -f "$store/episode_$ep.hdf5" ] || fail "segment $id not stored (episode_$ep.hdf5)"
done <<<"$sealed_ids"
total=$(awk '{s += $2} END {print s}' <<<"$sealed_ids")
stored=$("${admin[@]}" round status 1 --json | /usr/bin/python3 -c \
  'import json,sys; print(json.load(sys.stdin)["stored_policy"])') || fail "round status"
[ "$stored" -eq "$total" ] || fail "ledger counts $stored policy frames, the station sealed $total"
echo "link cut for 10 s mid-upload: $count segments ($total frames) sealed, each stored once;" \
     "ledger $stored frames"
