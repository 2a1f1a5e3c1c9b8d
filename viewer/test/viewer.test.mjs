// The viewer in headless Chromium (Debian's, through playwright-core) on a saved map: it loads,
// a typed query paints the queried object hottest, and a click on it selects its segment.
// FA_BIN (the fa binary) and FA_TEST_MAP (a map with a fire extinguisher: make demo's
// out/demo/map by default) come from the environment; the test skips without them.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import path from 'node:path';
import { startServer, launch, chromiumPath } from './browser.mjs';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const fa = process.env.FA_BIN || path.join(root, 'build/fa');
const map = process.env.FA_TEST_MAP || path.join(root, 'out/demo/map');
const shots = process.env.FA_SCREENSHOTS || '';
const missing = [fa, map, chromiumPath].filter((p) => !existsSync(p));

test('the viewer shows the map, highlights the queried object and picks it', { skip: missing.length ? 'missing: ' + missing.join(', ') : false, timeout: 180000 }, async () => {
  const srv = await startServer(fa, map);
  const browser = await launch();
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    const errors = [];
    page.on('pageerror', (e) => errors.push(e.message));
    const t0 = Date.now();
    await page.goto(srv.url);
    const timings = await page.evaluate(() => window.faViewer.ready);
    const loadWall = Date.now() - t0;
    assert.ok(timings.mesh_bytes > 0, 'the mesh arrived');
    const triangles = await page.evaluate(() => window.faViewer.state.triangles);
    assert.ok(triangles > 1000, `a real mesh (${triangles} triangles)`);

    await page.fill('#query', 'fire extinguisher');
    await page.click('button[type=submit]');
    await page.waitForFunction(() => window.faViewer.state.lastQuery?.text === 'fire extinguisher');
    const top = await page.evaluate(() => window.faViewer.state.lastQuery.top[0]);
    assert.ok(top, 'a hit');
    // Fly to the best hit (its list entry), then look at the screen where it projects.
    await page.click('#hits li');
    await page.waitForFunction(() => window.faViewer.state.selected?.score !== undefined);
    const at = await page.evaluate(([x, y, z]) => {
      const v = window.faViewer;
      v.render();
      const p = v.toView([x, y, z]).project(v.camera);
      const r = document.querySelector('#view canvas').getBoundingClientRect();
      return { x: r.left + (p.x + 1) / 2 * r.width, y: r.top + (1 - p.y) / 2 * r.height, w: r.width, h: r.height, left: r.left, top: r.top };
    }, top.centroid);
    const png = await page.screenshot(shots ? { path: path.join(shots, 'viewer-query.png') } : {});
    // The hottest pixels (turbo's red end) of the map view lie around the hit.
    const hot = await page.evaluate(async ({ b64, at }) => {
      const img = new Image();
      img.src = 'data:image/png;base64,' + b64;
      await img.decode();
      const c = document.createElement('canvas');
      c.width = img.width, c.height = img.height;
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      let n = 0, near = 0, best = null, bestD = Infinity;
      for (let y = at.top; y < at.top + at.h; ++y)
        for (let x = at.left; x < at.left + at.w; ++x) {
          const i = 4 * (y * c.width + x);
          if (d[i] > 170 && d[i + 1] < 110 && d[i + 2] < 80) {
            ++n;
            const dist = Math.hypot(x - at.x, y - at.y);
            if (dist < 0.2 * at.h) ++near;
            if (dist < bestD) bestD = dist, best = { x, y };
          }
        }
      return { n, near, best };
    }, { b64: png.toString('base64'), at: { ...at, left: Math.round(at.left), top: Math.round(at.top), w: Math.round(at.w), h: Math.round(at.h) } });
    assert.ok(hot.n > 50, `hot pixels shown (${hot.n})`);
    assert.ok(hot.near / hot.n > 0.5, `most hot pixels are at the extinguisher (${hot.near} of ${hot.n})`);
    // Clicking there selects the extinguisher's segment (or one merged into its hit).
    await page.evaluate(() => { window.faViewer.state.selected = null; });
    const t1 = Date.now();
    await page.mouse.click(hot.best.x + 0.5, hot.best.y + 0.5);  // the highlighted pixel nearest the hit's centroid
    await page.waitForFunction(() => window.faViewer.state.selected?.score !== undefined);
    const picked = await page.evaluate(() => ({ sel: window.faViewer.state.selected, pick_ms: window.faViewer.state.timings.pick_ms }));
    const ids = [top.segment, ...top.merged.map((m) => m.segment)];
    assert.ok(ids.includes(picked.sel.segment), `picked segment ${picked.sel.segment}, the hit is ${ids}`);
    const after = await page.evaluate(() => window.faViewer.state.timings);
    console.log(JSON.stringify({ load_wall_ms: loadWall, triangles, ...after, pick_wall_ms: Date.now() - t1, hot }));
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    srv.proc.kill();
  }
});
