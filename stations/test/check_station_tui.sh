#!/usr/bin/env bash
# `hilumi station`'s live table the way an operator sees it: run in tmux (a real terminal),
# read back with capture-pane (DDS domain 143, no coordinator: the stations wait for a
# round). On the terminal: one line per station and one totals line, each exactly once
# (redrawn in place, not scrolled), saying what the station waits for; a second capture
# 1.5 s later still shows one table; Enter (the operator's key) prints that the subtask was
# marked done, above the table, which is still there once. Into a pipe: plain `station`
# and `totals` lines.
# Usage: check_station_tui.sh HILUMI WORKDIR
set -u
bin=$1
work=$2
rm -rf "$work" && mkdir -p "$work"
session="hilumi-station-tui-$$"
trap 'tmux kill-session -t "$session" 2>/dev/null' EXIT
fail() {
  echo "FAIL: $*"
  exit 1
}
command -v tmux > /dev/null || fail "tmux is not installed (deploy/packages.txt)"
tmux new-session -d -s "$session" -x 220 -y 30 \
  "$bin station --sim --count 2 --sites a,b --domain 143 --spool $work/spool --duration-s 8; sleep 30" ||
  fail "cannot start tmux"
sleep 3
first=$(tmux capture-pane -p -t "$session")
sleep 1.5
second=$(tmux capture-pane -p -t "$session")
# The operator's key: Enter marks the subtask done at the first station (no echo).
tmux send-keys -t "$session" Enter
sleep 0.8
third=$(tmux capture-pane -p -t "$session")
grep -q '^a/sim-000: the operator marked the subtask done$' <<<"$third" ||
  fail "Enter did not mark the subtask done:
$third"
for screen in "$first" "$second" "$third"; do
  for row in '^a/sim-000 ' '^b/sim-000 ' '^2 stations (2 idle)'; do
    n=$(grep -c "$row" <<<"$screen")
    [ "$n" -eq 1 ] || fail "'$row' is on the screen $n times, expected once:
$screen"
  done
  grep -q '^a/sim-000 .*idle .*fps .*waiting for a round' <<<"$screen" ||
    fail "the station line does not say what it waits for:
$screen"
done
# Into a pipe: plain lines, no cursor movement.
"$bin" station --sim --count 1 --sites a --domain 143 --spool "$work/spool2" --duration-s 2.5 \
  --log-every-s 1 > "$work/pipe.txt" 2>&1 || fail "station exited $?: $(cat "$work/pipe.txt")"
grep -q $'\033' "$work/pipe.txt" && fail "escape sequences in piped output"
grep -q '^station a/sim-000 ' "$work/pipe.txt" || fail "no station line: $(cat "$work/pipe.txt")"
grep -q '^totals 1 stations' "$work/pipe.txt" || fail "no totals line"
grep -q '^stopped: 1 stations' "$work/pipe.txt" || fail "no summary at the end"
echo "station table: one line per station and a totals line, redrawn in place in tmux;" \
     "plain lines into a pipe"
