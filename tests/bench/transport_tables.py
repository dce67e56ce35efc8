#!/usr/bin/env python3
"""Tables for run_transport_bench.sh from the CSV lines its programs print.

  transport_tables.py best RESULTS REQ REP PAYLOAD  name of the best raw config
  transport_tables.py tables RESULTS                markdown tables on stdout

RESULTS has one line per run: "<section>,<run>,<line the program printed>"
(bench_util.h has the field lists). The best raw configuration of a vendor
pair for a payload is the one with the lowest p50 + p99 in the back-to-back
raw runs, among those with no timeout, error or trip over 50 ms.
"""
import csv
import statistics
import sys
from collections import defaultdict

RTT = ["kind", "impl", "requester", "replier", "config", "payload", "rate", "requested", "ok",
       "timeouts", "errors", "p50_us", "p90_us", "p99_us", "max_us", "mean_us", "over_50ms",
       "seconds", "first_tries", "first_reply_ms"]
TPUT = ["kind", "impl", "publisher", "subscriber", "config", "profile", "received", "gaps",
        "out_of_order", "mw_lost", "seconds", "samples_per_s", "mb_per_s"]
PUB = ["kind", "impl", "publisher", "config", "profile", "written", "write_errors", "seconds",
       "written_per_s", "max_write_ms", "max_failed_write_ms"]
SHORT = {"fastdds": "Fast DDS", "cyclonedds": "Cyclone"}


def load(path):
    rows = []
    with open(path) as f:
        for fields in csv.reader(f):
            if len(fields) < 3:
                continue
            section, run, kind = fields[0], fields[1], fields[2]
            names = {"rtt": RTT, "tput": TPUT, "pub": PUB}.get(kind)
            if names is None or len(fields) - 2 != len(names):
                continue
            row = dict(zip(names, fields[2:]))
            row["section"], row["run"] = section, run
            rows.append(row)
    return rows


def num(row, key):
    try:
        return float(row[key])
    except (KeyError, ValueError):
        return float("nan")


def clean(row):
    return (int(row["timeouts"]) == 0 and int(row["errors"]) == 0 and int(row["over_50ms"]) == 0
            and int(row["ok"]) == int(row["requested"]) and int(row["ok"]) > 0)


def best(rows, requester, replier, payload):
    """The raw config label with the lowest p50 + p99."""
    cands = [r for r in rows if r["section"] == "rawcfg" and r["kind"] == "rtt"
             and r["requester"] == requester and r["replier"] == replier
             and r["payload"] == payload and r["rate"] == "max" and clean(r)]
    if not cands:
        return ""
    return min(cands, key=lambda r: num(r, "p50_us") + num(r, "p99_us"))["config"]


def fmt_us(x):
    if x != x or x < 0:
        return "-"
    return f"{x / 1000:.2f} ms" if x >= 10000 else f"{x:.0f}"


def ratio(a, b):
    return a / b if b and b > 0 and a > 0 else float("nan")


def fmt_ratio(x):
    return "-" if x != x else f"{x:.2f}x"


def cell(text):
    """A config label in a markdown table cell: its '|' would split the cell."""
    return text.replace("|", "\\|")


def pair(row):
    return f"{SHORT[row['requester']]} -> {SHORT[row['replier']]}"


def faults(row):
    out = []
    if int(row["timeouts"]):
        out.append(f"{row['timeouts']} timeouts")
    if int(row["errors"]):
        out.append(f"{row['errors']} errors")
    if int(row["over_50ms"]):
        out.append(f"{row['over_50ms']} over 50 ms")
    if int(row["ok"]) + int(row["timeouts"]) + int(row["errors"]) < int(row["requested"]):
        out.append(f"only {row['ok']}/{row['requested']} in time limit")
    return ", ".join(out) if out else "none"


def first(row):
    return f"{num(row, 'first_reply_ms'):.0f} ({row['first_tries']})"


def rtt_table(rows, title):
    print(f"\n### {title}\n")
    print("| requester -> replier | config | payload | rate | n | p50 us | p99 us | max us | faults |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {pair(r)} | {r['impl']} {cell(r['config'])} | {r['payload']} | {r['rate']} | {r['ok']} "
              f"| {fmt_us(num(r, 'p50_us'))} | {fmt_us(num(r, 'p99_us'))} | "
              f"{fmt_us(num(r, 'max_us'))} | {faults(r)} |")


def median(values):
    values = sorted(v for v in values if v == v)
    return statistics.median(values) if values else float("nan")


def merged(runs):
    """One row standing for repeats of a cell: medians of p50 and p99, faults summed."""
    out = dict(runs[0])
    for key in ("p50_us", "p99_us", "max_us", "first_reply_ms"):
        out[key] = str(median(num(r, key) for r in runs))
    out["max_us"] = str(max(num(r, "max_us") for r in runs))
    for key in ("requested", "ok", "timeouts", "errors", "over_50ms"):
        out[key] = str(sum(int(r[key]) for r in runs))
    out["first_tries"] = str(max(int(r["first_tries"]) for r in runs))
    out["p99_runs"] = "/".join(fmt_us(num(r, "p99_us")) for r in runs)
    out["reps"] = len(runs)
    return out


def main_table(rows):
    runs = [r for r in rows if r["section"] == "main" and r["kind"] == "rtt"]
    cells = defaultdict(list)
    order = []
    for r in runs:
        key = (r["requester"], r["replier"], r["payload"], r["rate"], r["impl"])
        if key not in cells:
            order.append(key)
        cells[key].append(r)
    print("\n### Round trip: hilumi against the best raw configuration (ratio = hilumi / raw)\n")
    print("Medians over the repeats of a cell (n = round trips per run x runs); the p99 "
          "columns list every run's p99.\n")
    print("| requester -> replier | payload | rate | n | raw p50 | raw p99 | hilumi p50 | hilumi p99 "
          "| ratio p50 | ratio p99 | faults (hilumi; raw) | goal | first reply ms (tries), hilumi; raw |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key in order:
        if key[4] != "hilumi":
            continue
        raw_key = key[:4] + ("raw",)
        if raw_key not in cells:
            continue
        r, b = merged(cells[key]), merged(cells[raw_key])
        r50, r99 = ratio(num(r, "p50_us"), num(b, "p50_us")), ratio(num(r, "p99_us"), num(b, "p99_us"))
        ok = clean(r) and r50 <= 2.0 and r99 <= 2.0
        n = f"{int(r['ok']) // r['reps']} x {r['reps']}"
        print(f"| {pair(r)} | {r['payload']} | {r['rate']} | {n} | {fmt_us(num(b, 'p50_us'))} | "
              f"{b['p99_runs']} | {fmt_us(num(r, 'p50_us'))} | {r['p99_runs']} | "
              f"{fmt_ratio(r50)} | {fmt_ratio(r99)} | {faults(r)}; {faults(b)} | "
              f"{'met' if ok else '**not met**'} | {first(r)}; {first(b)} |")
    print("\nRaw configurations used (requester|replier):\n")
    seen = set()
    for r in runs:
        if r["impl"] == "raw" and (r["requester"], r["replier"], r["payload"]) not in seen:
            seen.add((r["requester"], r["replier"], r["payload"]))
            print(f"- {pair(r)}, {r['payload']}: `{r['config']}`")


def tput_tables(rows):
    subs = {r["run"]: r for r in rows if r["kind"] == "tput"}
    pubs = {r["run"]: r for r in rows if r["kind"] == "pub"}
    listed = [(subs[k], pubs.get(k)) for k in subs]
    runs = [(s, p) for s, p in listed if s["section"] in ("tput", "tputcfg")]
    print("\n### Throughput runs (one publisher -> one subscriber, ~40 KB Observation, back-to-back)\n")
    print("| pub -> sub | impl config | profile | written/s | write errors | max write ms "
          "| received/s | MB/s | gaps (lost) | loss % |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s, p in listed:
        rec, gaps = int(s["received"]), int(s["gaps"])
        loss = 100.0 * gaps / (rec + gaps) if rec + gaps else 0
        pw = p["written_per_s"] if p else "-"
        pe = p["write_errors"] if p else "-"
        pm = p["max_write_ms"] if p else "-"
        print(f"| {SHORT[p['publisher']] if p else '?'} -> {SHORT[s['subscriber']]} | {s['impl']} "
              f"{cell(s['config'])} | {s['profile']} | {pw} | {pe} | {pm} | {s['samples_per_s']} | "
              f"{s['mb_per_s']} | {gaps} | {loss:.1f} |")
    print("\n### Throughput: hilumi against the best raw run of the same QoS\n")
    print("| pub -> sub | profile | best raw config | raw received/s | hilumi received/s | ratio | "
          "hilumi gaps | goal (>= 0.8x) |")
    print("|---|---|---|---|---|---|---|---|")
    by = defaultdict(list)
    for s, p in runs:
        by[(s["publisher"], s["subscriber"], s["profile"])].append((s, p))
    for (publisher, subscriber, profile), items in by.items():
        raws = [s for s, _ in items if s["impl"] == "raw"]
        hil = [s for s, _ in items if s["impl"] == "hilumi"]
        if not raws or not hil:
            continue
        b = max(raws, key=lambda s: num(s, "samples_per_s"))
        h = hil[0]
        x = ratio(num(h, "samples_per_s"), num(b, "samples_per_s"))
        print(f"| {SHORT[publisher]} -> {SHORT[subscriber]} | {profile} | {cell(b['config'])} | {b['samples_per_s']} | "
              f"{h['samples_per_s']} | {fmt_ratio(x)} | {h['gaps']} | "
              f"{'met' if x >= 0.8 else '**not met**'} |")


def tables(rows):
    main_table(rows)
    rtt_table([r for r in rows if r["section"] == "rawcfg" and r["kind"] == "rtt"],
              "Raw DDS configurations, back-to-back (the best per vendor pair and payload is the "
              "baseline)")
    rtt_table([r for r in rows if r["section"] == "whatif" and r["kind"] == "rtt"],
              "Other what-ifs (raw and hilumi)")
    tput_tables(rows)


def run(argv):
    if len(argv) == 6 and argv[1] == "best":
        print(best(load(argv[2]), argv[3], argv[4], argv[5]))
    elif len(argv) == 3 and argv[1] == "tables":
        tables(load(argv[2]))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    run(sys.argv)
