// The FindAnything operator viewer: the map's mesh (per-vertex colour, one geometry per
// submap placed by its pose), a text query whose activation is painted on the mesh as a heat
// map, the best objects with their 3-D boxes, and picking through per-vertex segment ids.
// Talks to the server it was loaded from (same origin; the token cookie rides along).
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { computeBoundsTree, disposeBoundsTree, acceleratedRaycast } from 'three-mesh-bvh';

// Picking through a bounding-volume hierarchy per submap (three-mesh-bvh): a brute-force ray
// test over a million triangles takes longer than a click may.
THREE.BufferGeometry.prototype.computeBoundsTree = computeBoundsTree;
THREE.BufferGeometry.prototype.disposeBoundsTree = disposeBoundsTree;
THREE.Mesh.prototype.raycast = acceleratedRaycast;

const $ = (id) => document.getElementById(id);
const state = {
  submaps: [],          // {id, mesh, segments: Uint32Array, base: Uint8Array (RGB), colour: BufferAttribute}
  boxes: [],
  hits: [],
  version: -1,
  lastQuery: null,
  selected: null,
  timings: {},
};

// ---- scene ------------------------------------------------------------------------------
const container = $('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
// A cut above head height takes the ceiling off, so the rooms are seen from above.
const ceilingCut = new THREE.Plane(new THREE.Vector3(0, 0, -1), 1e9);
renderer.clippingPlanes = [ceilingCut];
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x15171a);
const camera = new THREE.PerspectiveCamera(60, 1, 0.05, 500);
camera.up.set(0, 0, 1);  // the map's W is z-up
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = false;
scene.add(new THREE.HemisphereLight(0xffffff, 0x444450, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.2);
sun.position.set(3, -5, 10);
scene.add(sun);
const cameraMarker = new THREE.Mesh(new THREE.ConeGeometry(0.15, 0.35, 4), new THREE.MeshBasicMaterial({ color: 0x44d7ff }));
cameraMarker.visible = false;
scene.add(cameraMarker);
// The camera's path (from the status polls) and, while exploring, the mission's goal.
const pathPoints = [];
const pathLine = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x44d7ff }));
pathLine.frustumCulled = false;
scene.add(pathLine);
const goalMarker = new THREE.Mesh(new THREE.SphereGeometry(0.15, 16, 8), new THREE.MeshBasicMaterial({ color: 0x7cff6b }));
goalMarker.visible = false;
scene.add(goalMarker);

function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h, false);
  renderer.domElement.style.width = w + 'px';
  renderer.domElement.style.height = h + 'px';
  camera.aspect = w / Math.max(1, h);
  camera.updateProjectionMatrix();
  render();
}
function render() { renderer.render(scene, camera); }
controls.addEventListener('change', render);
window.addEventListener('resize', resize);

// ---- the mesh (GET /api/mesh, FAMESH01: see src/fa/serve/mesh_codec.hpp) -----------------
function parseMeshes(buf) {
  const magic = new TextDecoder().decode(new Uint8Array(buf, 0, 8));
  if (magic !== 'FAMESH01') throw new Error('not an FAMESH01 buffer');
  const dv = new DataView(buf);
  let at = 8;
  const version = dv.getUint32(at, true), count = dv.getUint32(at + 4, true);
  at += 8;
  const out = [];
  for (let k = 0; k < count; ++k) {
    const id = dv.getUint32(at, true), n = dv.getUint32(at + 4, true), t = dv.getUint32(at + 8, true);
    at += 16;
    const T = new Float32Array(buf, at, 16); at += 64;
    const positions = new Float32Array(buf, at, 3 * n); at += 12 * n;
    const rgba = new Uint8Array(buf, at, 4 * n); at += 4 * n;
    const segments = new Uint32Array(buf, at, n); at += 4 * n;
    const index = new Uint32Array(buf, at, 3 * t); at += 12 * t;
    out.push({ id, T, positions, rgba, segments, index });
  }
  return { version, submaps: out };
}

async function loadMesh() {
  const t0 = performance.now();
  const res = await fetch('api/mesh');
  if (!res.ok) throw new Error('GET /api/mesh: ' + res.status);
  const buf = await res.arrayBuffer();
  const t1 = performance.now();
  const parsed = parseMeshes(buf);
  for (const s of state.submaps) { scene.remove(s.mesh); s.mesh.geometry.disposeBoundsTree(); s.mesh.geometry.dispose(); }
  state.submaps = [];
  const material = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide });
  const bounds = new THREE.Box3();
  let triangles = 0;
  for (const p of parsed.submaps) {
    const n = p.segments.length;
    const base = new Uint8Array(3 * n);
    for (let i = 0; i < n; ++i) { base[3 * i] = p.rgba[4 * i]; base[3 * i + 1] = p.rgba[4 * i + 1]; base[3 * i + 2] = p.rgba[4 * i + 2]; }
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(p.positions, 3));
    const colour = new THREE.BufferAttribute(base.slice(), 3, true);
    g.setAttribute('color', colour);
    g.setIndex(new THREE.BufferAttribute(p.index, 1));
    g.computeVertexNormals();
    g.computeBoundingBox();
    g.computeBoundingSphere();
    g.computeBoundsTree();
    const mesh = new THREE.Mesh(g, material);
    mesh.matrixAutoUpdate = false;
    mesh.matrix.fromArray(p.T);  // column-major T_WK
    mesh.matrixWorldNeedsUpdate = true;
    mesh.userData.submap = p.id;
    scene.add(mesh);
    mesh.updateMatrixWorld(true);
    bounds.union(g.boundingBox.clone().applyMatrix4(mesh.matrix));
    triangles += p.index.length / 3;
    state.submaps.push({ id: p.id, mesh, segments: p.segments, base, colour });
  }
  state.version = parsed.version;
  state.triangles = triangles;
  if (state.lastQuery) paintActivation(state.lastQuery);
  const first = state.bounds === undefined;
  state.bounds = bounds;
  if (!bounds.isEmpty()) ceilingCut.constant = Math.min(bounds.max.z - 0.3, bounds.min.z + 2.0);
  if (first && !bounds.isEmpty()) frame(bounds, 0.9);
  render();
  state.timings.mesh_fetch_ms = t1 - t0;
  state.timings.mesh_build_ms = performance.now() - t1;
  state.timings.mesh_bytes = buf.byteLength;
}

/// Looks at a box from above and a little south (over the ceiling cut), far enough to hold it.
function frame(box, scale) {
  const c = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3());
  const r = Math.max(size.x, size.y, size.z, 0.5) * scale;
  controls.target.copy(c);
  camera.position.set(c.x, c.y - 0.45 * r, c.z + 1.0 * r);
  camera.lookAt(c);
  controls.update();
}

// ---- queries ----------------------------------------------------------------------------
// The heat colour map (turbo, polynomial fit), from the median activation (dark blue) to the
// best (red), the same range rule as fa query --png; segments below the median and vertices
// without a segment are grey, so the best matches stand out.
function turbo(x) {
  x = Math.min(1, Math.max(0, x));
  const r = 0.13572138 + x * (4.61539260 + x * (-42.66032258 + x * (132.13108234 + x * (-152.94239396 + x * 59.28637943))));
  const g = 0.09140261 + x * (2.19418839 + x * (4.84296658 + x * (-14.18503333 + x * (4.27729857 + x * 2.82956604))));
  const b = 0.10667330 + x * (12.64194608 + x * (-60.58204836 + x * (110.36276771 + x * (-89.90310912 + x * 27.34824973))));
  return [r, g, b].map((v) => Math.round(255 * Math.min(1, Math.max(0, v))));
}

function paintActivation(reply) {
  const t0 = performance.now();
  const all = [];
  const bySubmap = new Map();
  for (const a of reply.activation) {
    const m = new Map();
    for (let k = 0; k < a.segments.length; ++k) { m.set(a.segments[k], a.scores[k]); all.push(a.scores[k]); }
    bySubmap.set(a.submap, m);
  }
  all.sort((x, y) => x - y);
  const lo = all.length ? all[Math.floor(all.length / 2)] : 0, hi = all.length ? all[all.length - 1] : 1;
  const span = Math.max(1e-6, hi - lo);
  const lut = new Map();  // score -> colour, computed once per distinct score
  for (const s of state.submaps) {
    const m = bySubmap.get(s.id) || new Map();
    const c = s.colour.array;
    const seg = s.segments;
    let lastId = -1, lastCol = null;
    for (let i = 0; i < seg.length; ++i) {
      const id = seg[i];
      if (id !== lastId) {
        lastId = id;
        const score = id ? m.get(id) : undefined;
        if (score === undefined || score < lo) lastCol = null;
        else {
          lastCol = lut.get(score);
          if (!lastCol) { lastCol = turbo((score - lo) / span); lut.set(score, lastCol); }
        }
      }
      if (lastCol) { c[3 * i] = lastCol[0]; c[3 * i + 1] = lastCol[1]; c[3 * i + 2] = lastCol[2]; }
      else { c[3 * i] = 90; c[3 * i + 1] = 90; c[3 * i + 2] = 90; }
    }
    s.colour.needsUpdate = true;
  }
  render();
  state.timings.recolour_ms = performance.now() - t0;
}

function showHits(reply) {
  for (const b of state.boxes) scene.remove(b);
  state.boxes = [];
  state.hits = reply.top;
  const list = $('hits');
  list.innerHTML = '';
  const answer = $('answer');
  answer.className = reply.match ? '' : 'nomatch';
  answer.textContent = reply.match
    ? `"${reply.text}": best ${reply.best_score.toFixed(3)} (encode ${reply.encode_ms.toFixed(1)} ms, rank ${reply.rank_ms.toFixed(1)} ms)`
    : `"${reply.text}": no match (best ${reply.best_score === null ? '-' : reply.best_score.toFixed(3)} < ${reply.no_match_below})`;
  reply.top.forEach((h, k) => {
    const li = document.createElement('li');
    li.innerHTML = `segment ${h.segment} <span class="score">${h.score.toFixed(3)}</span><br><small>${h.voxels} voxels at (${h.centroid.map((v) => v.toFixed(2)).join(', ')})</small>`;
    li.onclick = () => select(h.segment, h.submap);
    li.dataset.segment = h.segment;
    list.appendChild(li);
    if (h.bbox_min) {
      const box = new THREE.Box3(new THREE.Vector3(...h.bbox_min), new THREE.Vector3(...h.bbox_max));
      const helper = new THREE.Box3Helper(box, k === 0 ? 0xff3030 : 0xffa040);
      helper.userData.segment = h.segment;
      scene.add(helper);
      state.boxes.push(helper);
    }
  });
}

async function runQuery(text) {
  const t0 = performance.now();
  const res = await fetch('api/query', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ text, top: 5 }) });
  const reply = await res.json();
  const t1 = performance.now();
  if (!res.ok) { $('answer').className = 'nomatch'; $('answer').textContent = reply.error; return reply; }
  state.lastQuery = reply;
  paintActivation(reply);
  showHits(reply);
  state.timings.query_roundtrip_ms = t1 - t0;
  state.timings.query_to_paint_ms = performance.now() - t1;
  return reply;
}

// ---- picking (segment ids per vertex) ---------------------------------------------------
const raycaster = new THREE.Raycaster();
function pickAt(clientX, clientY) {
  const t0 = performance.now();
  const r = renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((clientX - r.left) / r.width) * 2 - 1, -((clientY - r.top) / r.height) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  // The first surface that is drawn: the ceiling cut hides what lies above it.
  const hit = raycaster.intersectObjects(state.submaps.map((s) => s.mesh), false).find((h) => ceilingCut.distanceToPoint(h.point) >= 0);
  state.timings.pick_ms = performance.now() - t0;
  if (!hit) return null;
  const s = state.submaps.find((x) => x.mesh === hit.object);
  const id = s.segments[hit.face.a] || s.segments[hit.face.b] || s.segments[hit.face.c];
  return id ? { segment: id, submap: s.id, point: hit.point.toArray() } : null;
}

async function select(segment, submap) {
  state.selected = { segment, submap };
  for (const li of $('hits').children) li.classList.toggle('selected', Number(li.dataset.segment) === segment);
  const res = await fetch('api/segments/' + segment);
  const info = await res.json();
  const box = $('selection');
  box.style.display = 'block';
  if (!res.ok) { box.textContent = info.error; return; }
  const part = info.parts.find((p) => p.submap === submap) || info.parts[0];
  let score = null;
  if (state.lastQuery) for (const a of state.lastQuery.activation) if (a.submap === part.submap) { const k = a.segments.indexOf(segment); if (k >= 0) score = a.scores[k]; }
  state.selected.score = score;
  box.textContent = `segment ${segment} (submap ${part.submap})\n${part.voxels} voxels, centroid (${part.centroid.map((v) => v.toFixed(2)).join(', ')})` +
    (score === null ? '' : `\nscore for "${state.lastQuery.text}": ${score.toFixed(3)}`);
  if (part.bbox_min) {
    const b = new THREE.Box3(new THREE.Vector3(...part.bbox_min), new THREE.Vector3(...part.bbox_max));
    frame(b.expandByScalar(1.0), 2.5);
    render();
  }
}

renderer.domElement.addEventListener('pointerdown', (e) => { state.down = [e.clientX, e.clientY]; });
renderer.domElement.addEventListener('pointerup', (e) => {
  if (!state.down || Math.hypot(e.clientX - state.down[0], e.clientY - state.down[1]) > 4) return;  // a drag, not a click
  const p = pickAt(e.clientX, e.clientY);
  if (p) select(p.segment, p.submap);
});

// ---- status and live updates ------------------------------------------------------------
async function poll() {
  try {
    const st = await (await fetch('api/status')).json();
    const mb = (x) => (x / 1048576).toFixed(0) + ' MB';
    $('status').textContent = `map v${st.version}: ${st.submaps} submap(s), ${st.segments} segments, ${st.frames} frames\n` +
      `server ${mb(st.rss_bytes)} (map ${mb(st.map_bytes || 0)}), ${(state.triangles || 0).toLocaleString()} triangles shown` +
      (st.mission ? `\nmission: ${st.mission.done ? 'done (' + st.mission.end + ')' : `t=${st.mission.t_s.toFixed(1)} s, ${st.mission.mode ?? 'exploring'}, query "${st.mission.query ?? '-'}", ` +
        `explored ${st.mission.explored_m3.toFixed(0)} m3, coverage ${(100 * st.mission.coverage).toFixed(0)} %`}` +
        (st.mission.found?.length ? `\nfound: ${st.mission.found.map((f) => `${f.query} at ${f.t_s.toFixed(1)} s`).join(', ')}` : '') : '');
    if (st.T_WC) {
      cameraMarker.visible = true;
      cameraMarker.position.set(...st.T_WC.p);
      const last = pathPoints[pathPoints.length - 1];
      const p = new THREE.Vector3(...st.T_WC.p);
      if (!last || last.distanceTo(p) > 0.05) {
        pathPoints.push(p);
        pathLine.geometry.setFromPoints(pathPoints);
      }
    }
    if (st.mission && !st.mission.done) $('mission').hidden = false;
    if (st.mission && st.mission.goal_W && !st.mission.done) {
      goalMarker.visible = true;
      goalMarker.position.set(...st.mission.goal_W);
    } else {
      goalMarker.visible = false;
    }
    render();
    if (st.version !== state.version && st.version > 0) await loadMesh();
  } catch (e) {
    $('status').textContent = 'server unreachable: ' + e.message;
  }
  setTimeout(poll, 2000);
}

$('query-form').addEventListener('submit', (e) => { e.preventDefault(); const t = $('query').value.trim(); if (t) runQuery(t); });

// ---- the mission: commands (POST /api/mission/*) and its events, pushed on the Foxglove
// protocol's /mission/events channel (the same WebSocket an operator's Lichtblick uses) ----
const events = [];
async function missionCommand(action, body) {
  const res = await fetch('api/mission/' + action, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: body ? JSON.stringify(body) : '' });
  const j = await res.json();
  if (!res.ok) showEvent({ event: 'refused', message: j.error || String(res.status) });
  return res.status;
}
$('mission-form').addEventListener('submit', (e) => { e.preventDefault(); const t = $('mission-query').value.trim(); if (t) missionCommand('query', { text: t }); });
$('mission-stop').addEventListener('click', () => missionCommand('stop'));
$('mission-return').addEventListener('click', () => missionCommand('return'));

function describe(ev) {
  const t = ev.t_s !== undefined ? `t=${ev.t_s.toFixed(1)} s ` : '';
  switch (ev.event) {
    case 'found': return `${t}FOUND "${ev.query}" (score ${ev.score.toFixed(2)}${ev.on_target === false ? ', not the true object' : ''})`;
    case 'query': return `${t}exploring under "${ev.query}"${ev.source === 'operator' ? ' (operator)' : ''}`;
    case 'stop': return `${t}hovering (operator)`;
    case 'return': return `${t}returning to the launch point (operator)`;
    case 'home': return `${t}back at the launch point`;
    case 'return_blocked': return `${t}no known free way back yet`;
    case 'lost': return `${t}SLAM lost track: holding position`;
    case 'relaunch': return `${t}relaunching after a tracking loss`;
    case 'refused': return `refused: ${ev.message}`;
    default: return `${t}${ev.event}`;
  }
}
function showEvent(ev) {
  if (ev.event === 'brake' || ev.event === 'tracking' || ev.event === 'return_path') return;  // routine
  events.push(ev);
  const li = document.createElement('li');
  li.textContent = describe(ev);
  if (ev.event === 'found') li.className = 'found';
  else if (ev.event === 'refused' || ev.event === 'lost' || ev.event === 'return_blocked') li.className = 'notice';
  $('events').prepend(li);
  $('mission').hidden = false;
  if (ev.event === 'found' && ev.centroid_W) {
    // Fly the view to what was found.
    controls.target.set(...ev.centroid_W);
    controls.update();
    render();
  }
}
function connectEvents() {
  const url = (location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/';
  const ws = new WebSocket(url, 'foxglove.websocket.v1');
  ws.binaryType = 'arraybuffer';
  ws.onmessage = (m) => {
    if (typeof m.data === 'string') {
      const j = JSON.parse(m.data);
      if (j.op === 'advertise') {
        const ch = j.channels.find((c) => c.topic === '/mission/events');
        if (ch) ws.send(JSON.stringify({ op: 'subscribe', subscriptions: [{ id: 1, channelId: ch.id }] }));
      }
      return;
    }
    // Message data (opcode 1): subscription id (4), timestamp (8), payload.
    const v = new DataView(m.data);
    if (v.getUint8(0) !== 1 || v.getUint32(1, true) !== 1) return;
    showEvent(JSON.parse(new TextDecoder().decode(new Uint8Array(m.data, 13))));
  };
  ws.onclose = () => setTimeout(connectEvents, 2000);
  state.events_ws = ws;
}

// For tests and scripts: window.faViewer.
window.faViewer = { state, runQuery, pickAt, select, render, camera, scene, events, missionCommand, ready: null };
resize();
window.faViewer.ready = (async () => {
  const t0 = performance.now();
  await loadMesh();
  state.timings.load_ms = performance.now() - t0;
  poll();
  connectEvents();
  return state.timings;
})();
