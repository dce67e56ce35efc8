#!/usr/bin/python3
"""Checks a `hilumi demo` output directory against the files the processes left, read
independently: the episodes' frame counts with h5py, the ledger with sqlite3, the registry
files' SHA-256 with hashlib. Usage: check_demo.py OUT_DIR ROUNDS BUDGET COMPARE_SFT(0|1)."""
import glob
import hashlib
import json
import os
import sqlite3
import sys

import h5py

out, rounds, budget, compare = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
report = json.load(open(os.path.join(out, "report.json")))
failures = []


def check(ok, what):
    if not ok:
        failures.append(what)


check(report["schema"] == "hilumi.demo_report", "schema")
check(report["budget"] == budget and report["rounds"] == rounds, "flags in the report")
sites = report["sites"]
for seed in report["seeds"]:
    d = os.path.join(out, "seed-%d" % seed["seed"])
    check(len(seed["rounds"]) == rounds + 1, "seed %d: rounds 0..%d" % (seed["seed"], rounds))
    check(seed["tau_p"] > 0 and seed["tau_a"] > 0, "thresholds calibrated")
    db = sqlite3.connect("file:%s?mode=ro" % os.path.join(d, "ledger.db"), uri=True)
    phases = dict(db.execute("SELECT round, phase FROM rounds").fetchall())
    for row in seed["rounds"][1:]:
        r = row["round"]
        check(phases.get(r) == "done", "round %d phase in the ledger: %s" % (r, phases.get(r)))
        for stream in ("advantage", "policy"):
            check(row[stream + "_frames"] == budget, "round %d %s frames in the report" % (r, stream))
            total = 0
            for site in sites:
                files = glob.glob(os.path.join(d, "data/rounds/%d/%s/%s/episode_*.hdf5" % (r, stream, site)))
                frames = 0
                for f in files:
                    with h5py.File(f, "r") as h:
                        frames += h["/observations/qpos"].shape[0]
                        check(h["/observations/qpos"].shape[0] >= 2, "%s has fewer than 2 frames" % f)
                # B / n per site, the first B mod n sites in name order one more
                share = budget // len(sites) + (1 if sorted(sites).index(site) < budget % len(sites) else 0)
                check(frames == share, "round %d %s %s: %d frames in the files, share %d" % (r, stream, site, frames, share))
                check(row["sites"][site][stream] == share, "round %d %s %s in the report" % (r, stream, site))
                total += frames
            check(total == budget, "round %d %s: %d frames in all" % (r, stream, total))
        lineage = json.load(open(os.path.join(d, "models/demo/r%d/lineage.json" % r)))
        for kind in ("policy", "advantage"):
            m = lineage[kind]
            check(hashlib.sha256(open(m["uri"], "rb").read()).hexdigest() == m["sha256"],
                  "round %d %s: registry file hash" % (r, kind))
            check(m["parent_version"] == "demo/r%d/%s" % (r - 1, kind), "round %d %s parent" % (r, kind))
        check(row["policy_version"] == "demo/r%d/policy" % r, "version in the report")
        check(0 <= row["eval"]["tps"] <= 1, "eval in [0, 1]")
        evals = [("HIL-UMI", row["eval"])]
        if compare:
            check("sft_eval" in row, "round %d: SFT evaluated" % r)
            evals.append(("SFT", row["sft_eval"]))
        # off-base = the mean of its three situations; TPS = the mean of base and off-base
        for arm, e in evals:
            by = e["ood"]["by_situation"]
            check(sorted(by) == ["distractor", "drop", "perturbed"], "%s round %d situations" % (arm, r))
            check(all(by[s]["episodes"] == report["eval_episodes"] for s in by), "%s episodes per situation" % arm)
            check(e["base"]["episodes"] == report["eval_episodes"], "%s base episodes" % arm)
            check(e["ood"]["episodes"] == 3 * report["eval_episodes"], "%s off-base episodes" % arm)
            succ = sum(by[s]["success"] for s in by) / 3
            check(abs(e["ood"]["success"] - succ) < 1e-9, "%s round %d off-base success" % (arm, r))
            check(abs(e["success"] - (e["base"]["success"] + succ) / 2) < 1e-9, "%s round %d success" % (arm, r))
            ood = sum(by[s]["tps"] for s in by) / 3
            check(abs(e["ood"]["tps"] - ood) < 1e-9, "%s round %d off-base TPS %.4f, mean of situations %.4f" % (arm, r, e["ood"]["tps"], ood))
            check(abs(e["tps"] - (e["base"]["tps"] + ood) / 2) < 1e-9, "%s round %d TPS is the mean of base and off-base" % (arm, r))
        if compare:
            sft = os.path.join(d, "sft/r%d" % r)
            n = 0
            for f in glob.glob(os.path.join(sft, "episode_*.hdf5")):
                with h5py.File(f, "r") as h:
                    n += h["/observations/qpos"].shape[0]
            check(n == budget, "SFT round %d holds %d frames, B = %d" % (r, n, budget))
    check(len(seed["energy_scores"]) > 0, "ES samples recorded")
check(report["summary"]["budgets_equal_every_round"] is True, "summary says budgets equal")
# the summary's per-kind means are the means over the seeds of each round's figures
for row in report["summary"]["rounds"]:
    r = row["round"]
    for kind, key in (("base_tps", "base"), ("ood_tps", "ood")):
        values = [s["rounds"][r]["eval"][key]["tps"] for s in report["seeds"]]
        mean = sum(values) / len(values)
        check(abs(row["hil_" + kind]["mean"] - mean) < 1e-9, "summary round %d hil_%s" % (r, kind))
        if compare and r > 0:
            values = [s["rounds"][r]["sft_eval"][key]["tps"] for s in report["seeds"]]
            check(abs(row["sft_" + kind]["mean"] - sum(values) / len(values)) < 1e-9,
                  "summary round %d sft_%s" % (r, kind))
html = open(os.path.join(out, "index.html")).read()
check(html.count("<svg") == 4, "index.html has 4 plots")
check("tau_P" in html, "the ES plot has the tau_P line")
if failures:
    print("FAIL:\n  " + "\n  ".join(failures))
    sys.exit(1)
print("demo output checked: %d seed(s), %d round(s), B = %d" % (len(report["seeds"]), rounds, budget))
