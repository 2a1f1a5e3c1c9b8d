// fa's operator service under load (issue "The live operator service", its "Measure" list),
// side by side in one script: `make bench-serve` or
//   node viewer/bench/serve-bench.mjs [--scene DIR] [--map DIR] [--minutes M] [--out DIR]
//        [--clients nice|idle] [--fa-set KEY=VALUE ...] [--queue-limit BYTES]
//
// Phase 1, live: `fa map SCENE --serve --set pipeline.mode=online` replays the scene on a wall
// clock at its camera rate while 8 clients use it for M minutes (the replay ends first; the
// final map is served for the rest): 4 headless Chromium viewers (Debian's, playwright-core)
// that take the live block updates and query every 3 s, 4 Foxglove-protocol clients
// (@foxglove/ws-protocol) subscribed to every channel that call the /query service every
// second, and one HTTP client that POSTs /api/query four times a second. One protocol
// client stalls (stops reading its socket) in every other 10 s window from 20 s on: the
// others' latencies in stalled windows against the windows between them say what a stalled
// client costs the rest. Recorded: query latency (the server's similarity + ranking time
// `rank_ms`, the text encoder's `encode_ms` apart, and the round trip), the map's segments at
// that time, frames the mapper dropped for lack of time (frames_late), server RSS each second,
// the protocol clients' mesh bytes after their snapshot against the bytes of the blocks that
// really changed (protocol-0 decodes and checks every entity; the others only count bytes),
// the same for the viewers' HTTP block updates.
// Phase 2, a big map: `fa serve MAP` on a saved map (the demo building's SLAM map by default):
// a late-joining protocol client's whole-mesh snapshot, timed; the viewer's load, a query's
// recolouring and a pick, timed in the page.
// Writes OUT/serve.json and OUT/serve.png (memory and latency over time).
import { execFileSync, spawn } from 'node:child_process';
import { createHash } from 'node:crypto';
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launch, startServing } from '../test/browser.mjs';

const require = createRequire(import.meta.url);
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const WebSocket = require('ws');
const protobuf = require('protobufjs');
const descriptor = require('protobufjs/ext/descriptor');

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const arg = (name, def) => { const k = process.argv.indexOf(name); return k > 0 ? process.argv[k + 1] : def; };
const fa = process.env.FA_BIN || path.join(root, 'build/fa');
const scene = arg('--scene', path.join(root, 'out/demo/scene'));
const bigMap = arg('--map', path.join(root, 'out/bench-serve-slam-map'));
const minutes = Number(arg('--minutes', '10'));
const outDir = arg('--out', path.join(root, 'out/bench-serve'));
const seed = Number(arg('--seed', '1'));
const queueLimit = Number(arg('--queue-limit', String(4 << 20)));
/// --clients idle: the clients (this script and Chromium) run under SCHED_IDLE during the live
/// phase, taking only the CPU the server leaves (as on the operators' own machines); default
/// nice: nice 5 for this script, 10 for Chromium.
const idleClients = arg('--clients', 'nice') === 'idle';
/// --fa-set KEY=VALUE (repeatable): more fa settings for the live phase's server, e.g. serve.io_nice=5.
const faSets = process.argv.flatMap((a, i) => (a === '--fa-set' && process.argv[i + 1] ? ['--set', process.argv[i + 1]] : []));
const texts = ['fire extinguisher', 'exit sign', 'kitchen', 'chair', 'bed', 'bathroom', 'sofa', 'table', 'door', 'plant', 'lamp', 'shelf'];

const log = (...a) => console.error('[bench-serve]', ...a);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const quantile = (xs, q) => { if (!xs.length) return null; const s = [...xs].sort((a, b) => a - b); return s[Math.min(s.length - 1, Math.floor(q * s.length))]; };
const stats = (xs) => ({ n: xs.length, p50: quantile(xs, 0.5), p90: quantile(xs, 0.9), p99: quantile(xs, 0.99), max: xs.length ? Math.max(...xs) : null });
const bytes = (dv) => new Uint8Array(dv.buffer, dv.byteOffset, dv.byteLength);
// A deterministic choice of texts (the seed), so two runs ask the same questions.
let rng = seed >>> 0 || 1;
const rand = () => ((rng = (1103515245 * rng + 12345) >>> 0) / 4294967296);

async function until(cond, ms, what) {
  const t0 = Date.now();
  while (!cond()) {
    if (Date.now() - t0 > ms) throw new Error('timed out waiting for ' + what);
    await sleep(20);
  }
}

function decoderFor(channel) {
  const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, 'base64'));
  const r = protobuf.Root.fromDescriptor(set);
  return { update: r.lookupType(channel.schemaName), entity: r.lookupType('foxglove.SceneEntity'), deletion: r.lookupType('foxglove.SceneEntityDeletion') };
}

async function postQuery(url, text) {
  const t0 = performance.now();
  const res = await fetch(url + 'api/query', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ text, top: 5 }) });
  const j = await res.json();
  return { rtt_ms: performance.now() - t0, status: res.status, rank_ms: j.rank_ms, encode_ms: j.encode_ms };
}

/// A Foxglove-protocol client on every channel: mesh bytes against changed bytes after its
/// snapshot, and the /query service's round trip once a second.
function protocolClient(url, name, verify) {
  const ws = new WebSocket(url.replace(/^http/, 'ws'), [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const c = { name, ws, client, channels: [], subs: {}, mesh: null, held: new Map(), snapshotStamp: null, snapshotBytes: 0,
    updateBytes: 0, changedBytes: 0, resentBytes: 0, messages: 0, rtts: [], pending: new Map(), callId: 0, statuses: [], stalled: false, service: null };
  client.on('advertise', (chs) => {
    c.channels.push(...chs);
    for (const ch of chs) {
      c.subs[client.subscribe(ch.id)] = ch.topic;
      if (ch.topic === '/map/mesh') c.mesh = decoderFor(ch);
    }
  });
  client.on('advertiseServices', (s) => { c.service = s.find((x) => x.name === '/query') || c.service; });
  client.on('status', (s) => c.statuses.push(s.message));
  client.on('message', (m) => {
    ++c.messages;
    if (c.subs[m.subscriptionId] !== '/map/mesh' || !c.mesh) return;
    const wire = m.data.byteLength + 13;
    const stamp = String(m.timestamp);  // every message of one send has its send time
    const inSnapshot = c.snapshotStamp === null || c.snapshotStamp === stamp;
    if (c.snapshotStamp === null) c.snapshotStamp = stamp;
    if (inSnapshot) c.snapshotBytes += wire; else c.updateBytes += wire;
    if (!verify) return;  // the server sends every client the same: one client checks what it got
    const u = c.mesh.update.decode(bytes(m.data));
    for (const d of u.deletions) {
      if (!inSnapshot) c.changedBytes += c.mesh.deletion.encode(d).finish().length;
      if (d.type === 1) c.held.clear(); else c.held.delete(d.id);
    }
    for (const e of u.entities) {
      const size = c.mesh.entity.encode(e).finish().length;
      e.timestamp = null;  // the send time: not part of what the block is
      const h = createHash('sha1').update(c.mesh.entity.encode(e).finish()).digest('hex');
      if (!inSnapshot) { if (c.held.get(e.id) === h) c.resentBytes += size; else c.changedBytes += size; }
      c.held.set(e.id, h);
    }
  });
  client.on('serviceCallResponse', (r) => {
    const t0 = c.pending.get(r.callId);
    if (t0 !== undefined) { c.rtts.push({ t: Date.now(), ms: performance.now() - t0 }); c.pending.delete(r.callId); }
  });
  client.on('serviceCallFailure', (f) => c.pending.delete(f.callId));
  c.call = (text) => {
    if (!c.service || c.stalled) return;
    const id = ++c.callId;
    c.pending.set(id, performance.now());
    client.sendServiceCallRequest({ serviceId: c.service.id, callId: id, encoding: 'json', data: new TextEncoder().encode(JSON.stringify({ text, top: 5 })) });
  };
  c.stall = (on) => {
    c.stalled = on;
    const sock = ws._socket;
    if (!sock) return;
    if (on) sock.pause(); else sock.resume();
  };
  return c;
}

/// The clients stand for the operators' laptops: on this one machine they run at a lower CPU
/// priority than the server they measure (nice 5 for this script, 10 for Chromium; or
/// SCHED_IDLE with --clients idle), so what is measured is the server, not a 2-core machine
/// also rasterising four views in software. Called after fa is spawned (it keeps its priority).
function lowerPriority() {
  if (idleClients) {
    try { execFileSync('chrt', ['-a', '--idle', '-p', '0', String(process.pid)]); } catch (e) { log('could not make the clients idle: ' + e.message); }
    return;
  }
  try { os.setPriority(0, 5); } catch (e) { log('could not lower the clients\' priority: ' + e.message); }
}
/// Back to the normal policy after the live phase (SCHED_IDLE is inherited by what is spawned next).
function restorePriority() {
  if (idleClients) try { execFileSync('chrt', ['-a', '--other', '-p', '0', String(process.pid)]); } catch (e) { log('could not restore the priority: ' + e.message); }
}

// ---- phase 0: the same replay with no client (the peer of phase 1's mapping numbers) --------
async function replayAlone() {
  const work = mkdtempSync(path.join(os.tmpdir(), 'fa-bench-serve-'));
  const mapOut = path.join(work, 'map');
  const t0 = Date.now();
  const srv = await startServing(fa, ['map', scene, '--out', mapOut, '--serve', '127.0.0.1:0', '-q', '--set', 'pipeline.mode=online']);
  log(`alone: fa map ${scene} --serve, no client`);
  await until(() => existsSync(path.join(mapOut, 'map.json')), 900000, 'the replay without clients');
  const replay_s = (Date.now() - t0) / 1000;
  const st = await (await fetch(srv.url + 'api/status')).json();
  srv.proc.kill('SIGINT');
  await new Promise((r) => srv.proc.on('exit', r));
  await sleep(500);
  const j = JSON.parse(readFileSync(path.join(mapOut, 'map.json')));
  rmSync(work, { recursive: true, force: true });
  log(`alone: ${j.frames_late} late frames, replay ${replay_s.toFixed(0)} s`);
  return { replay_s, frames: j.frames_integrated, frames_late: j.frames_late, frames_not_integrated: j.frames_not_integrated, frames_semantic: j.frames_semantic,
    frames_depth_only: j.frames_depth_only, segments: j.segments, rss_at_end: st.rss_bytes };
}

// ---- phase 1: the live map under 8 clients -------------------------------------------------
async function livePhase() {
  const work = mkdtempSync(path.join(os.tmpdir(), 'fa-bench-serve-'));
  const mapOut = path.join(work, 'map');
  // The browsers start before the replay (an operator's browser is open before the robot
  // flies; four Chromiums starting cost this 2-core machine more than the mapper can spare).
  const browser = await launch({ nice: 10, idle: idleClients });  // this script still runs at its own priority here
  const pages = [];
  for (let k = 0; k < 4; ++k) {
    const ctx = await browser.newContext({ viewport: { width: 960, height: 600 } });
    const page = await ctx.newPage();
    page.on('pageerror', (e) => log(`viewer ${k}: ${e.message}`));
    await page.goto('about:blank');
    pages.push(page);
  }
  // A 4 MiB send-queue bound (16 MiB by default) so the stalled client overflows within its
  // 10 s window while the map streams about 2 MB/s: its updates are then skipped and coalesced.
  const srv = await startServing(fa, ['map', scene, '--out', mapOut, '--serve', '127.0.0.1:0', '-q', '--set', 'pipeline.mode=online',
    '--set', `serve.ws_queue_limit=${queueLimit}`, ...faSets]);
  lowerPriority();
  const t0 = Date.now();
  const T = () => (Date.now() - t0) / 1000;
  log(`live: fa map ${scene} --serve at ${srv.url}, ${minutes} min`);
  const stalledNow = () => T() >= 20 && Math.floor(T() / 10) % 2 === 0;  // [20,30), [40,50), ...
  const status = [];
  let segments = 0, mapDone = null;
  const http = [], browserQueries = [];
  const clients = [0, 1, 2, 3].map((k) => protocolClient(srv.url, `protocol-${k}`, k === 0));
  const staller = clients[3];
  for (const page of pages) await page.goto(srv.url, { timeout: 180000, waitUntil: 'domcontentloaded' });
  let running = true;
  const loops = [];
  loops.push((async () => {  // status, once a second
    while (running) {
      try {
        const st = await (await fetch(srv.url + 'api/status')).json();
        segments = st.segments || 0;
        status.push({ t: T(), rss: st.rss_bytes, map_bytes: st.map_bytes || 0, segments, frames: st.frames || 0, frames_late: st.frames_late || 0,
          ws_skipped: st.ws?.skipped ?? 0, stalled: staller.stalled, staller_queued: st.ws?.clients?.map((c) => c.queued_bytes) ?? [] });
      } catch (e) { log('status: ' + e.message); }
      if (!mapDone && existsSync(path.join(mapOut, 'map.json'))) { mapDone = T(); log(`live: the replay ended at ${mapDone.toFixed(0)} s`); }
      await sleep(1000);
    }
  })());
  loops.push((async () => {  // the HTTP client, 4 queries a second
    while (running) {
      try {
        const r = await postQuery(srv.url, texts[Math.floor(rand() * texts.length)]);
        if (r.status === 200) http.push({ t: T(), ...r, segments, replaying: !mapDone, stalled: staller.stalled });
      } catch (e) { log('query: ' + e.message); }
      await sleep(250);
    }
  })());
  loops.push((async () => {  // the protocol clients' service calls, and the stall windows
    while (running) {
      const stall = stalledNow();
      if (stall !== staller.stalled) staller.stall(stall);
      for (const c of clients) c.call(texts[Math.floor(rand() * texts.length)]);
      await sleep(1000);
    }
  })());
  pages.forEach((page, k) => loops.push((async () => {  // each viewer queries every 3 s
    await sleep(1000 * k);
    while (running) {
      try {
        const r = await page.evaluate(async (text) => {
          await window.faViewer.ready;
          if (!(window.faViewer.state.version > 0)) return null;  // no map yet
          await window.faViewer.runQuery(text);
          return window.faViewer.state.timings;
        }, texts[Math.floor(rand() * texts.length)]);
        if (r)
        browserQueries.push({ t: T(), rtt_ms: r.query_roundtrip_ms, paint_ms: r.query_to_paint_ms, recolour_ms: r.recolour_ms, stalled: staller.stalled });
      } catch (e) { log(`viewer ${k}: ${e.message}`); }
      await sleep(3000);
    }
  })()));
  const end = t0 + minutes * 60000;
  let lastLog = 0;
  while (Date.now() < end) {
    await sleep(1000);
    if (T() - lastLog >= 30) {
      lastLog = T();
      const st = status.at(-1) || {};
      log(`live: ${T().toFixed(0)} s of ${minutes * 60}, ${st.frames} frames (${st.frames_late} late), ${st.segments} segments, RSS ${(st.rss / 1048576).toFixed(0)} MiB, ${http.length} HTTP queries`);
    }
  }
  running = false;
  staller.stall(false);
  await Promise.allSettled(loops);
  const viewers = [];
  for (const page of pages) viewers.push(await page.evaluate(() => window.faViewer.state.timings));
  await browser.close();
  for (const c of clients) c.client.close();
  srv.proc.kill('SIGINT');
  await new Promise((r) => srv.proc.on('exit', r));
  const mapJson = existsSync(path.join(mapOut, 'map.json')) ? JSON.parse(readFileSync(path.join(mapOut, 'map.json'))) : {};
  rmSync(work, { recursive: true, force: true });

  const others = clients.filter((c) => c !== staller);
  const windowed = (xs, get) => ({ normal: stats(xs.filter((x) => x.t >= 10 && !x.stalled).map(get)), stalled: stats(xs.filter((x) => x.stalled).map(get)) });
  const svc = others.flatMap((c) => c.rtts.map((r) => ({ t: (r.t - t0) / 1000, ms: r.ms, stalled: null })));
  for (const r of svc) r.stalled = r.t >= 20 && Math.floor(r.t / 10) % 2 === 0;
  const ratio = (w) => (w.normal.p50 && w.stalled.p50 ? w.stalled.p50 / w.normal.p50 : null);
  const big = http.filter((q) => q.replaying && q.segments >= 1000);
  const rss = status.map((s) => s.rss);
  const afterReplay = status.filter((s) => mapDone && s.t >= mapDone + 10);
  const live = {
    scene, minutes, clients: idleClients ? 'SCHED_IDLE' : 'nice 5 (script), 10 (Chromium)', fa_sets: faSets.filter((x) => x !== '--set'), replay_s: mapDone, frames: mapJson.frames_integrated, frames_late: mapJson.frames_late,
    frames_not_integrated: mapJson.frames_not_integrated, frames_semantic: mapJson.frames_semantic, frames_depth_only: mapJson.frames_depth_only,
    segments_final: mapJson.segments, triangles_final: mapJson.mesh_triangles,
    query_http: {
      replaying_1000_segments: { rank_ms: stats(big.map((q) => q.rank_ms)), encode_ms: stats(big.map((q) => q.encode_ms)), rtt_ms: stats(big.map((q) => q.rtt_ms)) },
      replaying_all: { rank_ms: stats(http.filter((q) => q.replaying).map((q) => q.rank_ms)), rtt_ms: stats(http.filter((q) => q.replaying).map((q) => q.rtt_ms)) },
      after_replay: { rank_ms: stats(http.filter((q) => !q.replaying).map((q) => q.rank_ms)), rtt_ms: stats(http.filter((q) => !q.replaying).map((q) => q.rtt_ms)) },
    },
    stalled_client: {
      http_rtt_ms: windowed(http, (q) => q.rtt_ms), service_rtt_ms: windowed(svc, (q) => q.ms), viewer_rtt_ms: windowed(browserQueries, (q) => q.rtt_ms),
      staller_statuses: staller.statuses.filter((s) => /slow/.test(s)).slice(-1), server_skipped: status.at(-1)?.ws_skipped, queue_limit: queueLimit,
      max_queued_bytes: Math.max(0, ...status.flatMap((s) => s.staller_queued)),
    },
    memory: { rss_start: rss[0], rss_max: Math.max(...rss), rss_end: rss.at(-1), rss_at_replay_end: afterReplay[0]?.rss ?? null, rss_max_after_replay: afterReplay.length ? Math.max(...afterReplay.map((s) => s.rss)) : null },
    protocol_clients: clients.map((c) => ({ name: c.name, messages: c.messages, snapshot_bytes: c.snapshotBytes, update_bytes: c.updateBytes, changed_bytes: c.changedBytes,
      resent_bytes: c.resentBytes, update_over_changed: c.changedBytes ? c.updateBytes / c.changedBytes : null, service_calls: c.rtts.length })),
    // The clients that do not decode received as many bytes as the one that does (the server sends each the same).
    viewers: viewers.map((v) => ({ updates: v.mesh_updates, bytes: v.mesh_bytes_total, update_bytes: v.update_bytes_after_first, changed_bytes: v.changed_bytes_after_first,
      update_over_changed: v.changed_bytes_after_first ? v.update_bytes_after_first / v.changed_bytes_after_first : null, tiles: v.tiles, blocks: v.blocks })),
    browser_queries: { rtt_ms: stats(browserQueries.map((q) => q.rtt_ms)), paint_ms: stats(browserQueries.map((q) => q.paint_ms)) },
  };
  for (const k of ['http_rtt_ms', 'service_rtt_ms', 'viewer_rtt_ms']) live.stalled_client[k].stalled_over_normal_p50 = ratio(live.stalled_client[k]);
  return { live, series: { status, http } };
}

// ---- phase 2: a big saved map: a late joiner and the viewer ---------------------------------
async function bigPhase() {
  // (This script's raised niceness cannot be lowered again: fa serve inherits it, and Chromium still runs 5 below it.)
  const srv = await startServing(fa, ['serve', bigMap, '-q', '--listen', '127.0.0.1:0']);
  const st = await (await fetch(srv.url + 'api/status')).json();
  log(`big map: ${bigMap}, ${st.submaps} submaps, ${st.segments} segments`);
  // The late joiner's snapshot over the Foxglove protocol.
  const ws = new WebSocket(srv.url.replace(/^http/, 'ws'), [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  let mesh = null, sub = null, t0 = 0, last = 0, triangles = 0, entities = 0, wire = 0;
  const got = [];  // decoded after the snapshot: the time is the time to receive it
  client.on('advertise', (chs) => {
    const ch = chs.find((c) => c.topic === '/map/mesh');
    if (!ch) return;
    mesh = decoderFor(ch);
    t0 = performance.now();
    sub = client.subscribe(ch.id);
  });
  client.on('message', (m) => {
    if (m.subscriptionId !== sub) return;
    wire += m.data.byteLength + 13;
    got.push(m.data);
    last = performance.now();
  });
  await until(() => last > 0, 60000, 'the late snapshot');
  while (performance.now() - last < 3000) await sleep(100);  // the snapshot's last message
  client.close();
  for (const d of got) {
    const u = mesh.update.decode(bytes(d));
    for (const e of u.entities) { ++entities; for (const t of e.triangles) triangles += t.indices.length / 3; }
  }
  const late = { snapshot_ms: last - t0, triangles, entities, bytes: wire, messages: got.length };
  log(`big map: a late protocol client had ${triangles} triangles in ${late.snapshot_ms.toFixed(0)} ms`);
  // The same over HTTP (what a viewer asks first).
  const h0 = performance.now();
  const blocksBytes = (await (await fetch(srv.url + 'api/mesh/blocks/0')).arrayBuffer()).byteLength;
  const http = { blocks_ms: performance.now() - h0, bytes: blocksBytes };
  // The viewer.
  const browser = await launch({ nice: 5 });
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  const w0 = Date.now();
  await page.goto(srv.url);
  const load = await page.evaluate(async () => {
    const v = window.faViewer;
    const t = await v.ready;
    const gl = document.querySelector('#view canvas').getContext('webgl2') || document.querySelector('#view canvas').getContext('webgl');
    const f0 = performance.now();
    v.render();
    gl.finish();  // the frame drawn (a software GL here)
    return { ...t, frame_ms: performance.now() - f0, shown_ms: performance.now() - v.state.t_start, triangles: v.state.triangles };
  });
  load.goto_to_shown_ms = Date.now() - w0;
  const q = await page.evaluate(async () => {
    const v = window.faViewer;
    await v.runQuery('fire extinguisher');
    return { ...v.state.timings, top: v.state.lastQuery.top[0] };
  });
  await page.waitForFunction(() => window.faViewer.state.timings.trees_ready_ms !== undefined, null, { timeout: 120000 });
  const pick = await page.evaluate(async (c) => {
    const v = window.faViewer;
    await v.select(c.segment, c.submap);  // flies the view to it
    v.render();
    const p = v.toView(c.centroid).project(v.camera);
    const r = document.querySelector('#view canvas').getBoundingClientRect();
    const picked = v.pickAt(r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height);
    return { pick_ms: v.state.timings.pick_ms, picked: picked?.segment ?? null, trees_ready_ms: v.state.timings.trees_ready_ms };
  }, q.top);
  await page.screenshot({ path: path.join(outDir, 'serve-viewer-slam.png') });
  await browser.close();
  srv.proc.kill('SIGINT');
  return { map: bigMap, submaps: st.submaps, segments: st.segments, late_joiner: late, http_whole_mesh: http,
    viewer: { load_ms: load.load_ms, shown_ms: load.shown_ms, goto_to_shown_ms: load.goto_to_shown_ms, first_frame_ms: load.frame_ms, triangles: load.triangles, tiles: load.tiles,
      mesh_fetch_ms: load.mesh_fetch_ms, mesh_build_ms: load.mesh_build_ms, query_rtt_ms: q.query_roundtrip_ms, recolour_ms: q.recolour_ms, reply_to_paint_ms: q.query_to_paint_ms,
      pick_ms: pick.pick_ms, picked_segment: pick.picked, hit_segment: q.top.segment, hit_merged: q.top.merged.map((m) => m.segment), trees_ready_ms: pick.trees_ready_ms } };
}

// ---- the picture: RSS and query latency over time ------------------------------------------
async function plot(series, live, file) {
  const W = 1100, H = 620, L = 70, R = 20, top = 40, mid = 320, bot = 580;
  const tmax = Math.max(...series.status.map((s) => s.t), 1);
  const x = (t) => L + (W - L - R) * t / tmax;
  const rssMax = Math.max(...series.status.map((s) => s.rss)) * 1.1;
  const y1 = (v) => mid - 20 - (mid - 20 - top) * v / rssMax;
  const qmax = Math.max(5, quantile(series.http.map((q) => q.rtt_ms), 0.99) * 1.2);
  const y2 = (v) => bot - (bot - mid - 20) * Math.min(v, qmax) / qmax;
  const line = (pts) => pts.map((p, k) => `${k ? 'L' : 'M'}${p[0].toFixed(1)},${p[1].toFixed(1)}`).join('');
  let bands = '';
  for (let t = 20; t < tmax; t += 20) bands += `<rect x="${x(t)}" y="${top}" width="${x(Math.min(t + 10, tmax)) - x(t)}" height="${bot - top}" fill="#f3e3e3"/>`;
  const replay = live.replay_s ? `<line x1="${x(live.replay_s)}" x2="${x(live.replay_s)}" y1="${top}" y2="${bot}" stroke="#888" stroke-dasharray="4"/><text x="${x(live.replay_s) + 4}" y="${top + 14}" font-size="12">replay ends</text>` : '';
  const dots = (get, colour) => series.http.map((q) => `<circle cx="${x(q.t).toFixed(1)}" cy="${y2(get(q)).toFixed(1)}" r="1.6" fill="${colour}"/>`).join('');
  const svg = `<svg xmlns="http://www.w3.org/2000/svg" width="${W}" height="${H}" font-family="sans-serif">
    <rect width="${W}" height="${H}" fill="white"/>${bands}${replay}
    <text x="${L}" y="24" font-size="15">fa map --serve (${path.basename(live.scene)}, online, wall clock) with 4 viewers, 4 Foxglove clients and an HTTP client; red bands: one client stalled</text>
    <path d="${line(series.status.map((s) => [x(s.t), y1(s.rss)]))}" stroke="#1f5fbf" fill="none" stroke-width="2"/>
    <path d="${line(series.status.map((s) => [x(s.t), y1(s.map_bytes)]))}" stroke="#7a9" fill="none" stroke-width="1.5"/>
    <text x="${L + 8}" y="${(top + mid) / 2 + 30}" font-size="12">server RSS (blue), the map's bytes (green), MiB</text>
    ${[0, 0.25, 0.5, 0.75, 1].map((f) => `<text x="${L - 6}" y="${y1(f * rssMax / 1.1) + 4}" font-size="11" text-anchor="end">${(f * rssMax / 1.1 / 1048576).toFixed(0)}</text>`).join('')}
    ${[0, 0.5, 1].map((f) => `<text x="${L - 6}" y="${y2(f * qmax) + 4}" font-size="11" text-anchor="end">${(f * qmax).toFixed(0)}</text>`).join('')}
    ${dots((q) => q.rtt_ms, '#d33')}${dots((q) => q.rank_ms, '#222')}
    <text x="${L + 8}" y="${mid + 14}" font-size="12">POST /api/query: round trip (red) and similarity + ranking (black), ms (clipped at ${qmax.toFixed(0)} ms)</text>
    <line x1="${L}" x2="${W - R}" y1="${bot}" y2="${bot}" stroke="#000"/><text x="${W - R - 60}" y="${bot + 16}" font-size="12">${tmax.toFixed(0)} s</text>
  </svg>`;
  const browser = await launch();
  const page = await browser.newPage({ viewport: { width: W, height: H } });
  await page.setContent(`<body style="margin:0">${svg}</body>`);
  await page.screenshot({ path: file });
  await browser.close();
}

mkdirSync(outDir, { recursive: true });
if (process.argv.includes('--plot-only')) {  // the picture again from a finished run's files
  await plot(JSON.parse(readFileSync(path.join(outDir, 'serve-series.json'))), JSON.parse(readFileSync(path.join(outDir, 'serve.json'))).live, path.join(outDir, 'serve.png'));
  process.exit(0);
}
for (const [what, p] of [['the fa binary (make)', fa], ['the demo scene (make demo, or --scene DIR)', scene], ['Chromium (make test installs it)', '/usr/bin/chromium']])
  if (!existsSync(p)) { console.error(`bench-serve: ${p} is missing: ${what}`); process.exit(2); }
if (!existsSync(bigMap)) {
  log(`building the big map: fa map ${scene} --poses slam --out ${bigMap}`);
  await new Promise((resolve, reject) => {
    const p = spawn(fa, ['map', scene, '--poses', 'slam', '--out', bigMap, '-q'], { stdio: ['ignore', 'ignore', 'inherit'] });
    p.on('exit', (code) => (code === 0 ? resolve() : reject(new Error(`fa map exited ${code}`))));
  });
}
const alone = process.argv.includes('--no-alone') ? null : await replayAlone();
const { live, series } = await livePhase();
restorePriority();
const big = await bigPhase();
const result = { machine: { cpus: os.cpus().length, model: os.cpus()[0]?.model, node: process.version }, build: 'Release', alone, live, big };
writeFileSync(path.join(outDir, 'serve.json'), JSON.stringify(result, null, 1));
writeFileSync(path.join(outDir, 'serve-series.json'), JSON.stringify(series));
await plot(series, live, path.join(outDir, 'serve.png'));
log(`wrote ${path.join(outDir, 'serve.json')}, serve.png, serve-viewer-slam.png`);
console.log(JSON.stringify(result, null, 1));
