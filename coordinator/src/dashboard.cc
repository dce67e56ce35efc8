// The coordinator's dashboard page (docs/coordinator.md, "Dashboard"). One
// self-contained document: no external scripts, styles or fonts, so it works
// on a lab network without internet. Everything it shows comes from
// POST /api/admin with the admin token, the same verbs as `hilumi admin`.
#include "dashboard.h"

namespace hilumi::coordinator {

std::string_view DashboardHtml() {
  return R"html(<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>hilumi coordinator</title>
<style>
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 80em; }
h1 { font-size: 1.4em; margin-bottom: 0.2em; }
h2 { font-size: 1.1em; margin-top: 1.4em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; }
th, td { text-align: left; padding: 0.2em 0.8em 0.2em 0; vertical-align: top; }
.error { color: #a00; font-weight: bold; min-height: 1.2em; }
.muted { color: #777; }
.site { margin: 0.6em 0; }
.bar { flex: none; position: relative; width: 30em; height: 1.2em; background: #eee; border: 1px solid #bbb; }
.bar .stored { position: absolute; left: 0; top: 0; bottom: 0; background: #3a7; }
.bar .reserved { position: absolute; top: 0; bottom: 0; background: #bdb; }
.bar .label { position: absolute; left: 0.4em; top: 0; font-size: 0.85em; line-height: 1.2em; }
.stream { display: flex; gap: 0.8em; align-items: center; margin: 0.15em 0; }
.stream .name { width: 6em; }
.stream .muted { white-space: nowrap; }
button { margin-right: 0.3em; }
</style>
</head>
<body>
<h1>hilumi coordinator</h1>
<div class="muted" id="updated">not loaded yet</div>
<div id="login">
  <label>Admin token <input id="token" type="password" size="30"></label>
  <button id="use">Use</button>
  <span class="muted">(or open this page as /#token=...)</span>
</div>
<div class="error" id="error"></div>

<h2>Current round</h2>
<div id="current" class="muted">none</div>
<div id="progress"></div>
<div id="transitions"></div>

<h2>Round queue</h2>
<table id="rounds"><thead><tr>
  <th>round</th><th>task</th><th>phase</th><th>B per stream</th><th>stored (advantage / policy)</th>
  <th>starts</th><th>actions</th>
</tr></thead><tbody></tbody></table>

<h2>Sites</h2>
<table id="sites"><thead><tr><th>site</th><th>UTC offset</th><th>collection window (local)</th>
</tr></thead><tbody></tbody></table>

<h2>Stations</h2>
<table id="stations"><thead><tr><th>station</th><th>site</th><th>enrolled</th><th>online</th>
  <th>state</th><th>round / stream</th><th>recorded</th><th>spooled</th><th>acked</th>
  <th>last ES</th><th>last advantage</th>
</tr></thead><tbody></tbody></table>

<h2>Inference servers</h2>
<table id="servers"><thead><tr><th>server</th><th>alive</th><th>state</th><th>backend</th>
  <th>queue</th><th>mean latency</th><th>policy versions</th><th>advantage versions</th>
</tr></thead><tbody></tbody></table>

<h2>Recent triggers</h2>
<table id="triggers"><thead><tr><th>heard (UTC)</th><th>station</th><th>frame</th>
  <th>detector</th><th>score / threshold</th><th>message</th>
</tr></thead><tbody></tbody></table>

<script>
"use strict";
let token = sessionStorage.getItem("hilumi-token") || "";
let refused = false;  // the token was refused: stop asking until another is entered
const fromHash = /(?:^#|&)token=([^&]*)/.exec(location.hash);
if (fromHash) {
  try { token = decodeURIComponent(fromHash[1]); } catch (e) { token = fromHash[1]; }
  sessionStorage.setItem("hilumi-token", token);
  history.replaceState(null, "", location.pathname);  // keep the token out of the address bar
}
const $ = (id) => document.getElementById(id);
$("use").onclick = () => {
  token = $("token").value;
  refused = false;
  sessionStorage.setItem("hilumi-token", token);
  refresh();
};

async function call(verb, args) {
  const r = await fetch("/api/admin", {
    method: "POST",
    headers: {"Content-Type": "application/json", "Authorization": "Bearer " + token},
    body: JSON.stringify({verb: verb, args: args || {}}),
  });
  const body = await r.json();
  if (r.status === 403) refused = true;
  if (!r.ok) throw new Error(body.error || ("HTTP " + r.status));
  return body;
}

function cell(row, text) {
  const td = document.createElement("td");
  td.textContent = text;
  row.appendChild(td);
  return td;
}

function fill(tableId, rows, build) {
  const body = $(tableId).querySelector("tbody");
  body.replaceChildren();
  for (const x of rows) {
    const tr = document.createElement("tr");
    build(tr, x);
    body.appendChild(tr);
  }
}

function minutes(m) {
  const h = Math.floor(m / 60), mm = m % 60;
  return String(h).padStart(2, "0") + ":" + String(mm).padStart(2, "0");
}

function startsText(r) {
  if (r.start_at_ns > 0) return "at " + new Date(r.start_at_ns / 1e6).toISOString();
  if (r.after_previous) return "after the previous round";
  return "when started";
}

function action(td, label, verb, round, ask) {
  const b = document.createElement("button");
  b.textContent = label;
  b.onclick = async () => {
    const args = {round: round};
    if (ask) {
      const cause = prompt(label + " round " + round + ": cause?");
      if (!cause) return;
      args.cause = cause;
    }
    try { await call(verb, args); refresh(); } catch (e) { $("error").textContent = e.message; }
  };
  td.appendChild(b);
}

function num(v, digits) { return v === null || v === undefined ? "-" : Number(v).toFixed(digits); }

// What the stations say about one site and stream of the round.
function liveText(l) {
  if (!l) return "";
  return l.stations_online + " online, " + l.recorded + " recorded, " +
      num(l.ms_per_frame, 1) + " ms/frame, " + num(l.triggers_per_min, 0) + " triggers/min";
}

function bar(name, s, live) {
  const row = document.createElement("div");
  row.className = "stream";
  const label = document.createElement("span");
  label.className = "name";
  label.textContent = name;
  row.appendChild(label);
  const outer = document.createElement("div");
  outer.className = "bar";
  const share = Math.max(s.share, 1);
  const stored = document.createElement("div");
  stored.className = "stored";
  stored.style.width = (100 * s.stored / share) + "%";
  const reserved = document.createElement("div");
  reserved.className = "reserved";
  reserved.style.left = (100 * s.stored / share) + "%";
  reserved.style.width = (100 * s.reserved / share) + "%";
  const text = document.createElement("span");
  text.className = "label";
  text.textContent = s.stored + " / " + s.share + " stored, " + s.reserved + " leased";
  outer.append(reserved, stored, text);
  row.appendChild(outer);
  const leases = document.createElement("span");
  leases.className = "muted";
  leases.textContent = s.open_leases + (s.open_leases === 1 ? " open lease" : " open leases");
  row.appendChild(leases);
  const heard = document.createElement("span");
  heard.className = "muted live";
  heard.textContent = liveText(live);
  row.appendChild(heard);
  return row;
}

async function refresh() {
  if (!token || refused) {
    if (!token) $("error").textContent = "enter the admin token to see the coordinator";
    $("login").style.display = "";
    return;
  }
  try {
    const [rounds, sites, stations, servers, triggers] = await Promise.all(
        [call("round.list"), call("site.list"), call("station.list"), call("server.list"),
         call("trigger.list")]);
    $("error").textContent = "";
    $("login").style.display = "none";
    fill("rounds", rounds.rounds, (tr, r) => {
      cell(tr, r.round);
      cell(tr, r.task);
      cell(tr, r.phase).className = "phase";
      cell(tr, r.budget_frames);
      cell(tr, r.stored_advantage + " / " + r.stored_policy);
      cell(tr, startsText(r));
      const td = cell(tr, "");
      if (r.phase === "planned") action(td, "start", "round.start", r.round, false);
      if (r.phase === "collecting") action(td, "pause", "round.pause", r.round, true);
      if (r.phase === "paused") action(td, "resume", "round.resume", r.round, false);
      if (["planned", "collecting", "paused"].includes(r.phase)) {
        action(td, "abort", "round.abort", r.round, true);
      }
    });
    fill("sites", sites.sites, (tr, s) => {
      cell(tr, s.site);
      cell(tr, (s.utc_offset_min >= 0 ? "+" : "-") + minutes(Math.abs(s.utc_offset_min)));
      cell(tr, s.window_start_min === undefined ? "any time"
                                                : minutes(s.window_start_min) + "-" +
                                                  minutes(s.window_end_min));
    });
    fill("stations", stations.stations, (tr, s) => {
      cell(tr, s.station);
      cell(tr, s.site);
      cell(tr, s.enrolled ? "yes" : "NOT ENROLLED");
      const online = cell(tr, s.online ? "online" : "offline");
      if (!s.online) online.className = "muted";
      cell(tr, s.state === null ? "never heard" : s.state + (s.detail ? ": " + s.detail : ""));
      cell(tr, s.state === null ? "-" : s.round + " / " + s.stream);
      cell(tr, s.state === null ? "-" : s.frames_recorded);
      cell(tr, s.state === null ? "-" : s.frames_spooled);
      cell(tr, s.state === null ? "-" : s.frames_acked);
      cell(tr, num(s.last_energy_score, 4));
      cell(tr, num(s.last_advantage, 4));
    });
    fill("servers", servers.servers, (tr, s) => {
      cell(tr, s.server);
      cell(tr, s.alive ? "yes" : "LOST");
      cell(tr, s.state);
      cell(tr, s.backend);
      cell(tr, s.queue_depth + " / " + s.capacity);
      cell(tr, num(s.mean_latency_ms, 1) + " ms");
      cell(tr, s.policy_versions.join(", "));
      cell(tr, s.advantage_versions.join(", "));
    });
    fill("triggers", triggers.triggers, (tr, t) => {
      cell(tr, new Date(t.heard_ns / 1e6).toISOString().slice(11, 19));
      cell(tr, t.site + "/" + t.station);
      cell(tr, t.frame);
      cell(tr, t.kind);
      cell(tr, num(t.score, 4) + " / " + num(t.threshold, 4));
      cell(tr, t.message);
    });
    const live = rounds.rounds.filter((r) => ["collecting", "paused", "sealing"].includes(r.phase));
    const current = live.length > 0 ? live[0] : rounds.rounds[rounds.rounds.length - 1];
    const bars = [], changes = [];  // built first, swapped in at once (no blinking)
    if (current) {
      const st = await call("round.status", {round: current.round});
      $("current").className = "";
      $("current").textContent = "round " + st.round + " (" + st.task + "): " + st.phase +
          ", B = " + st.budget_frames + " per stream, stored " + st.stored_advantage +
          " advantage and " + st.stored_policy + " policy frames, epoch " + st.epoch;
      for (const p of st.progress) {
        const div = document.createElement("div");
        div.className = "site";
        div.dataset.site = p.site;
        const h = document.createElement("strong");
        h.textContent = "site " + p.site;
        div.appendChild(h);
        div.appendChild(bar("advantage", p.advantage, p.live && p.live.advantage));
        div.appendChild(bar("policy", p.policy, p.live && p.live.policy));
        bars.push(div);
      }
      const recent = st.transitions.slice(-5);
      for (const t of recent) {
        const line = document.createElement("div");
        line.className = "muted";
        line.textContent = new Date(t.stamp_ns / 1e6).toISOString() + "  " + t.from + " -> " +
            t.to + ": " + t.cause + " (" + t.actor + ")";
        changes.push(line);
      }
    } else {
      $("current").className = "muted";
      $("current").textContent = "no round planned yet";
    }
    $("progress").replaceChildren(...bars);
    $("transitions").replaceChildren(...changes);
    $("updated").textContent = "updated " + new Date().toISOString();
  } catch (e) {
    $("error").textContent = e.message;
    if (/token/.test(e.message)) $("login").style.display = "";
  }
}

refresh();
setInterval(refresh, 2000);
</script>
</body>
</html>
)html";
}

}  // namespace hilumi::coordinator
