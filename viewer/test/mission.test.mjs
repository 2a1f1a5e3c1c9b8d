// The operator and a flying mission (fa explore --serve): the viewer's mission panel changes
// the query and calls the MAV back (POST /api/mission/*), and the mission's events reach the
// page and a Foxglove protocol client (@foxglove/ws-protocol) on /mission/events the moment
// they happen. FA_BIN and FA_TEST_SCENE (a fa sim scene: make demo's out/demo/scene by
// default) come from the environment; the test skips without them.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync, mkdtempSync, rmSync } from 'node:fs';
import { createRequire } from 'node:module';
import { tmpdir } from 'node:os';
import { fileURLToPath } from 'node:url';
import path from 'node:path';
import { startServing, launch, chromiumPath } from './browser.mjs';

const require = createRequire(import.meta.url);
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const WebSocket = require('ws');

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const fa = process.env.FA_BIN || path.join(root, 'build/fa');
const scene = process.env.FA_TEST_SCENE || path.join(root, 'out/demo/scene');
const shots = process.env.FA_SCREENSHOTS || '';
const missing = [fa, scene, chromiumPath].filter((p) => !existsSync(p));

test('the operator redirects a flying mission and calls it back; its events are pushed', { skip: missing.length ? 'missing: ' + missing.join(', ') : false, timeout: 240000 }, async () => {
  const out = mkdtempSync(path.join(tmpdir(), 'fa-mission-'));
  // A long mission: it is still flying when the commands come (sim time runs faster than
  // real time here); killed at the end.
  const srv = await startServing(fa, ['explore', scene, '--query', 'fire extinguisher', '--minutes', '20', '--seed', '1', '--out', out, '--no-map', '-q',
    '--serve', '127.0.0.1:0']);
  const browser = await launch();
  // A Foxglove protocol client on the same port, subscribed to /mission/events.
  const ws = new WebSocket(srv.url.replace(/^http/, 'ws').replace(/\?.*$/, ''), [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const fox = new FoxgloveClient({ ws });
  const foxEvents = [];
  fox.on('advertise', (channels) => {
    const ch = channels.find((c) => c.topic === '/mission/events');
    if (ch) fox.subscribe(ch.id);
  });
  fox.on('message', (m) => foxEvents.push(JSON.parse(Buffer.from(m.data.buffer, m.data.byteOffset, m.data.byteLength).toString())));
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    const errors = [];
    page.on('pageerror', (e) => errors.push(e.message));
    await page.goto(srv.url);
    await page.evaluate(() => window.faViewer.ready);
    await page.waitForSelector('#mission:not([hidden])', { timeout: 60000 });
    // The mission finds its query (the demo: about 12 s of sim time), pushed to the page.
    await page.waitForFunction(() => window.faViewer.events.some((e) => e.event === 'found' && e.query === 'fire extinguisher'), null, { timeout: 120000 });
    // Explore under another query: the mission takes it at its next frame and says so.
    await page.fill('#mission-query', 'kitchen');
    await page.click('#mission-form button');
    await page.waitForFunction(() => window.faViewer.events.some((e) => e.event === 'query' && e.query === 'kitchen' && e.source === 'operator'), null, { timeout: 60000 });
    // Call it back: it returns along known free space and hovers at the launch point.
    await page.click('#mission-return');
    await page.waitForFunction(() => window.faViewer.events.some((e) => e.event === 'return'), null, { timeout: 60000 });
    await page.waitForFunction(() => window.faViewer.events.some((e) => e.event === 'home'), null, { timeout: 180000 });
    const status = await (await fetch(new URL('api/status', srv.url))).json();
    assert.equal(status.mission.mode, 'home');
    // A bad command is refused, shown, and changes nothing.
    const bad = await page.evaluate(() => window.faViewer.missionCommand('query', { text: '' }));
    assert.equal(bad, 400);
    if (shots) await page.screenshot({ path: path.join(shots, 'viewer-mission.png') });
    // The protocol client got the same events.
    const names = (list) => list.map((e) => e.event).filter((n) => ['query', 'return', 'home'].includes(n));
    const pageEvents = await page.evaluate(() => window.faViewer.events);
    for (const list of [pageEvents, foxEvents]) assert.ok(list.some((e) => e.event === 'found' && e.query === 'fire extinguisher'), JSON.stringify(list));
    assert.deepEqual(names(foxEvents).slice(-3), ['query', 'return', 'home']);
    assert.deepEqual(names(pageEvents).slice(-3), ['query', 'return', 'home']);
    assert.deepEqual(errors, []);
  } finally {
    fox.close();
    await browser.close();
    srv.proc.kill();
    rmSync(out, { recursive: true, force: true });
  }
});
