// The FindAnything operator viewer: the map's mesh (per-vertex colour, block updates drawn in
// tiles placed by their submap's pose), a text query whose activation is painted on the mesh as a heat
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
  submaps: [],          // the drawn tiles: {id (submap), mesh, segments: Uint32Array, base: Uint8Array (RGB), colour: BufferAttribute}
  revision: 0,          // the server's mesh-cache revision this viewer holds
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
// Everything in the map's frame W hangs under `world`, turned so that W's up (map.json's
// up_W, from the camera poses: a SLAM map's W is its first camera's frame) is the view's +z.
const world = new THREE.Group();
scene.add(world);
world.add(cameraMarker);
// The camera's path (from the status polls) and, while exploring, the mission's goal.
const pathPoints = [];
const pathLine = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x44d7ff }));
pathLine.frustumCulled = false;
world.add(pathLine);
const goalMarker = new THREE.Mesh(new THREE.SphereGeometry(0.15, 16, 8), new THREE.MeshBasicMaterial({ color: 0x7cff6b }));
goalMarker.visible = false;
world.add(goalMarker);
/// Stands the map on its up direction (GET /api/status's up_W).
function setUp(up) {
  if (!up) return;
  const u = new THREE.Vector3(...up).normalize();
  if (state.up && state.up.distanceTo(u) < 1e-3) return;
  state.up = u;
  world.quaternion.setFromUnitVectors(u, new THREE.Vector3(0, 0, 1));
  world.updateMatrixWorld(true);
  state.bounds = undefined;  // frame the map again, upright
}
/// A point in W, in the view's frame.
const toView = (p) => world.localToWorld(new THREE.Vector3(...p));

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

// ---- the mesh, block by block (GET /api/mesh/blocks/{revision}, FABLKS01: see
// src/fa/serve/mesh_codec.hpp). The viewer holds every block's part and the revision of the
// server's mesh cache it has seen; each update brings only the blocks changed since (and
// every submap's pose, which loop closures move), as nvblox streams its mesh, so a live map
// costs the wire what changed, not the whole mesh again. Blocks are drawn in tiles of 8^3
// blocks per submap (one geometry each): a changed block rebuilds its tile only, and the
// draw calls stay few.
const TILE = 8;
const blocks = new Map();  // "submap/x/y/z" -> {submap, tile, positions, rgba, segments, index}
const tiles = new Map();   // "submap/tx/ty/tz" -> {id (submap), key, keys (its blocks), mesh, segments, base, colour}
const poses = new Map();   // submap -> Float32Array(16), column-major T_WK
const material = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide });

function parseBlocks(buf) {
  const magic = new TextDecoder().decode(new Uint8Array(buf, 0, 8));
  if (magic !== 'FABLKS01') throw new Error('not an FABLKS01 buffer');
  const dv = new DataView(buf);
  let at = 8;
  const u32 = () => { const v = dv.getUint32(at, true); at += 4; return v; };
  const i32 = () => { const v = dv.getInt32(at, true); at += 4; return v; };
  const version = u32(), full = (u32() & 1) === 1;
  const revision = u32() + 4294967296 * u32();
  const out = { version, full, revision, poses: [], removed: [], changed: [] };
  for (let k = 0, n = u32(); k < n; ++k) { const id = u32(); out.poses.push({ id, T: new Float32Array(buf, at, 16) }); at += 64; }
  for (let k = 0, n = u32(); k < n; ++k) out.removed.push({ submap: u32(), b: [i32(), i32(), i32()] });
  for (let k = 0, count = u32(); k < count; ++k) {
    const submap = u32(), b = [i32(), i32(), i32()], n = u32(), t = u32();
    const positions = new Float32Array(buf, at, 3 * n); at += 12 * n;
    const rgba = new Uint8Array(buf, at, 4 * n); at += 4 * n;
    const segments = new Uint32Array(buf, at, n); at += 4 * n;
    const index = new Uint32Array(buf, at, 3 * t); at += 12 * t;
    out.changed.push({ submap, b, positions, rgba, segments, index });
  }
  return out;
}

const tileKeyOf = (submap, b) => `${submap}/${Math.floor(b[0] / TILE)}/${Math.floor(b[1] / TILE)}/${Math.floor(b[2] / TILE)}`;

function dropTile(t) {
  world.remove(t.mesh);
  t.mesh.geometry.disposeBoundsTree();
  t.mesh.geometry.dispose();
}

/// The tile's geometry from its blocks' parts (concatenated), placed by its submap's pose.
function buildTile(key, id, keys) {
  let n = 0, m = 0;
  for (const k of keys) { const b = blocks.get(k); n += b.segments.length; m += b.index.length; }
  const positions = new Float32Array(3 * n), base = new Uint8Array(3 * n), segments = new Uint32Array(n), index = new Uint32Array(m);
  let v = 0, i = 0;
  for (const k of keys) {
    const b = blocks.get(k);
    positions.set(b.positions, 3 * v);
    segments.set(b.segments, v);
    for (let j = 0; j < b.segments.length; ++j) {
      base[3 * (v + j)] = b.rgba[4 * j]; base[3 * (v + j) + 1] = b.rgba[4 * j + 1]; base[3 * (v + j) + 2] = b.rgba[4 * j + 2];
    }
    for (let j = 0; j < b.index.length; ++j) index[i + j] = b.index[j] + v;
    v += b.segments.length;
    i += b.index.length;
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(positions, 3));
  const colour = new THREE.BufferAttribute(base.slice(), 3, true);
  g.setAttribute('color', colour);
  g.setIndex(new THREE.BufferAttribute(index, 1));
  g.computeVertexNormals();
  g.computeBoundingBox();
  g.computeBoundingSphere();
  // Its picking hierarchy comes after the map is shown (buildTrees).
  const mesh = new THREE.Mesh(g, material);
  mesh.matrixAutoUpdate = false;
  mesh.matrix.fromArray(poses.get(id) || new THREE.Matrix4().toArray());
  mesh.userData.submap = id;
  world.add(mesh);
  mesh.updateMatrixWorld(true);
  return { id, key, keys, mesh, segments, base, colour, triangles: m / 3 };
}

function applyBlocks(u) {
  if (u.full) {
    for (const t of tiles.values()) dropTile(t);
    tiles.clear();
    blocks.clear();
  }
  const dirty = new Set();
  for (const p of u.poses) {
    const T = Float32Array.from(p.T);
    const old = poses.get(p.id);
    poses.set(p.id, T);
    if (old && old.every((x, k) => x === T[k])) continue;
    for (const t of tiles.values()) if (t.id === p.id) { t.mesh.matrix.fromArray(T); t.mesh.matrixWorldNeedsUpdate = true; t.mesh.updateMatrixWorld(true); }
  }
  // Bytes accounting after the first load (fa bench serve): what came, and what of it was a
  // block that really changed (a removal, a new block, or different contents).
  const counted = state.revision > 0 && !u.full;
  let changedBytes = 0;
  const same = (a, b) => a.length === b.length && a.every((x, k) => x === b[k]);
  for (const r of u.removed) {
    const k = `${r.submap}/${r.b.join('/')}`;
    if (blocks.delete(k)) dirty.add(tileKeyOf(r.submap, r.b));
    changedBytes += 16;
  }
  for (const c of u.changed) {
    if (counted) {
      const old = blocks.get(`${c.submap}/${c.b.join('/')}`);
      if (!old || !same(old.positions, c.positions) || !same(old.rgba, c.rgba) || !same(old.segments, c.segments) || !same(old.index, c.index))
        changedBytes += 24 + 20 * c.segments.length + 4 * c.index.length;
    }
    // Copied out of the reply's buffer so the buffer can go.
    blocks.set(`${c.submap}/${c.b.join('/')}`, { submap: c.submap, tile: tileKeyOf(c.submap, c.b), positions: c.positions.slice(), rgba: c.rgba.slice(), segments: c.segments.slice(), index: c.index.slice() });
    dirty.add(tileKeyOf(c.submap, c.b));
  }
  if (dirty.size) {
    const members = new Map();
    for (const [k, b] of blocks) if (dirty.has(b.tile)) { if (!members.has(b.tile)) members.set(b.tile, []); members.get(b.tile).push(k); }
    for (const key of dirty) {
      const old = tiles.get(key);
      if (old) { dropTile(old); tiles.delete(key); }
      const keys = members.get(key);
      if (keys && keys.length) tiles.set(key, buildTile(key, Number(key.split('/')[0]), keys));
    }
  }
  state.submaps = [...tiles.values()];
  if (counted) state.timings.changed_bytes_after_first = (state.timings.changed_bytes_after_first || 0) + changedBytes;
  return dirty.size;
}

/// The tiles' picking hierarchies (three-mesh-bvh), built in slices of ~30 ms once the map is
/// on screen, so the map shows first; a pick before a tile has one tests its triangles one by
/// one (the same answer, slower).
let treesPending = false;
// A task after whatever is queued (input, fetch replies), without setTimeout's clamping.
const yieldChannel = new MessageChannel();
const yieldQueue = [];
yieldChannel.port1.onmessage = () => yieldQueue.shift()();
const yieldThen = (f) => { yieldQueue.push(f); yieldChannel.port2.postMessage(0); };
function buildTrees() {
  if (treesPending) return;
  treesPending = true;
  const step = () => {
    const t0 = performance.now();
    let left = false;
    for (const t of tiles.values()) {
      if (t.mesh.geometry.boundsTree) continue;
      if (performance.now() - t0 > 30) { left = true; break; }
      t.mesh.geometry.computeBoundsTree();
    }
    if (left) yieldThen(step);
    else { treesPending = false; state.timings.trees_ready_ms = performance.now() - state.t_start; }
  };
  yieldThen(step);
}

async function loadMesh() {
  const t0 = performance.now();
  const res = await fetch('api/mesh/blocks/' + state.revision);
  if (!res.ok) throw new Error('GET /api/mesh/blocks: ' + res.status);
  const buf = await res.arrayBuffer();
  const t1 = performance.now();
  const u = parseBlocks(buf);
  if (state.revision > 0 && !u.full) state.timings.update_bytes_after_first = (state.timings.update_bytes_after_first || 0) + buf.byteLength;
  const rebuilt = applyBlocks(u);
  state.version = u.version;
  state.revision = u.revision;
  const bounds = new THREE.Box3();
  let triangles = 0;
  for (const t of state.submaps) {
    bounds.union(t.mesh.geometry.boundingBox.clone().applyMatrix4(t.mesh.matrixWorld));
    triangles += t.triangles;
  }
  state.triangles = triangles;
  if (state.lastQuery && rebuilt) paintActivation(state.lastQuery);
  const first = state.bounds === undefined || state.bounds.isEmpty();
  state.bounds = bounds;
  if (!bounds.isEmpty()) ceilingCut.constant = Math.min(bounds.max.z - 0.3, bounds.min.z + 2.0);
  if (first && !bounds.isEmpty()) frame(bounds, 0.9);
  render();
  state.timings.mesh_fetch_ms = t1 - t0;
  state.timings.mesh_build_ms = performance.now() - t1;
  state.timings.mesh_bytes = buf.byteLength;
  state.timings.mesh_bytes_total = (state.timings.mesh_bytes_total || 0) + buf.byteLength;
  state.timings.mesh_updates = (state.timings.mesh_updates || 0) + 1;
  state.timings.tiles = tiles.size;
  state.timings.blocks = blocks.size;
  buildTrees();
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
  for (const b of state.boxes) world.remove(b);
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
      world.add(helper);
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
    frame(b.expandByScalar(1.0).applyMatrix4(world.matrixWorld), 2.5);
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
    setUp(st.up_W);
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
    // Drawn again only when the camera or the goal moved (a software GL draws a big map slowly).
    const shown = JSON.stringify([st.T_WC?.p, st.mission?.goal_W, st.mission?.done]);
    if (shown !== state.shown) { state.shown = shown; render(); }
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
    controls.target.copy(toView(ev.centroid_W));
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
window.faViewer = { state, runQuery, pickAt, select, render, camera, scene, events, missionCommand, toView, ready: null };
resize();
window.faViewer.ready = (async () => {
  const t0 = performance.now();
  state.t_start = t0;
  try { setUp((await (await fetch('api/status')).json()).up_W); } catch (e) { /* the poll reports it */ }
  // A live server may have no map yet (503): the polls load it once there is one.
  try { await loadMesh(); } catch (e) { $('status').textContent = 'waiting for the map: ' + e.message; }
  state.timings.load_ms = performance.now() - t0;
  poll();
  connectEvents();
  return state.timings;
})();
