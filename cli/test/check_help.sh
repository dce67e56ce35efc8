#!/usr/bin/env bash
# `hilumi --help` lists every subcommand of the design, and each group's line names all of
# that group's subcommands; unbuilt ones exit 2 and print nothing on stdout (no fake
# output); an unknown subcommand is named in the error, at any level.
# KEEP_GOING=1 runs every check and reports all failures.
set -u
bin=$1
failed=0
fail() {
  echo "FAIL: $*"
  failed=1
  [ "${KEEP_GOING:-0}" = 1 ] || exit 1
}
help=$("$bin" --help) || fail "--help failed"
for sub in demo station serve query coordinator admin trainer-bridge loadtest score sim dataset \
           train-reference; do
  grep -q "^  $sub " <<<"$help" || fail "--help does not list '$sub'"
done
# Each group's one-line description names every subcommand the group has.
for group in score sim dataset train-reference query; do
  line=$(grep "^  $group " <<<"$help")
  subs=$("$bin" "$group" --help | sed -n '/^Subcommands:/,$p' | sed -n 's/^  \([a-z-][a-z-]*\) .*/\1/p')
  [ -n "$subs" ] || fail "'hilumi $group --help' lists no subcommands"
  for sub in $subs; do
    grep -qw -- "$sub" <<<"${line#  $group }" ||
      fail "the --help line of '$group' does not mention '$sub': $line"
  done
done
for sub in station trainer-bridge loadtest; do  # each needs arguments or is unbuilt
  out=$("$bin" "$sub" 2>/dev/null); rc=$?
  [ $rc -eq 2 ] || fail "'hilumi $sub' exited $rc, expected 2"
  [ -z "$out" ] || fail "'hilumi $sub' printed on stdout: $out"
done
for words in "bogus" "sim bogus" "dataset chek" "score energyy --input x"; do
  # shellcheck disable=SC2086
  err=$("$bin" $words 2>&1 >/dev/null); rc=$?
  bad=$(grep -o "bogus\|chek\|energyy" <<<"$words")
  [ $rc -eq 2 ] || fail "'hilumi $words' exited $rc, expected 2"
  grep -q "'$bad' is not a subcommand of" <<<"$err" || fail "'hilumi $words' said: $err"
done
tmp=$(mktemp -d /tmp/hilumi-check-help.XXXXXX)  # one per run: parallel runs do not collide
trap 'rm -rf "$tmp"' EXIT
echo '{"human": [[0,0,0,1,0,0,0,0]], "samples": [[[0,0,0,1,0,0,0,0]]]}' > "$tmp/one_sample.json"
"$bin" score energy --input "$tmp/one_sample.json" 2> "$tmp/err.txt"; rc=$?
[ $rc -eq 2 ] || fail "N = 1 exited $rc, expected 2"
grep -q "N >= 2" "$tmp/err.txt" || fail "N = 1 error does not explain: $(cat "$tmp/err.txt")"
[ $failed = 0 ] || exit 1
echo "help and refusals OK"
