#!/usr/bin/env bash
# hilumi (Fast DDS backend) publishes the fixture; a C program built only from
# idl/ with idlc + Cyclone reads and checks it, then answers.
set -u
peer=$1; reader=$2; domain=$3
"$peer" --dds fastdds --domain "$domain" --fixture --timeout 40 > fixture.out 2>&1 &
pub=$!
"$reader" "$domain"; rc=$?
wait $pub; prc=$?
cat fixture.out
[ $rc -eq 0 ] && [ $prc -eq 0 ]
