#!/usr/bin/env bash
# Runs two interop peers on one domain, one per vendor, and fails unless both
# report every topic type identical. Usage: run_pair.sh PEER_BINARY DOMAIN
set -u
peer=$1
domain=$2
"$peer" --dds fastdds --domain "$domain" --seed 11 --peer-seed 22 > fastdds.out 2>&1 &
fast=$!
"$peer" --dds cyclonedds --domain "$domain" --seed 22 --peer-seed 11 > cyclonedds.out 2>&1
cyc=$?
wait $fast
fst=$?
echo "== Fast DDS peer (received from Cyclone DDS), exit $fst"; cat fastdds.out
echo "== Cyclone DDS peer (received from Fast DDS), exit $cyc"; cat cyclonedds.out
[ $fst -eq 0 ] && [ $cyc -eq 0 ]
