// The Foxglove WebSocket protocol with its reference client (@foxglove/ws-protocol): the
// channels and the service are advertised, a subscriber to /map/mesh decodes SceneUpdates
// (protobuf, with the schema the server advertised) holding one entity per block with
// triangles, /tf holds the submap anchors, the /query service answers, /query/objects then
// shows the hits; a late joiner gets the whole map.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync } from 'node:fs';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';
import path from 'node:path';
import { startServer } from './browser.mjs';

const require = createRequire(import.meta.url);
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const WebSocket = require('ws');
const protobuf = require('protobufjs');
const descriptor = require('protobufjs/ext/descriptor');

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const fa = process.env.FA_BIN || path.join(root, 'build/fa');
const map = process.env.FA_TEST_MAP || path.join(root, 'out/demo/map');
const missing = [fa, map].filter((p) => !existsSync(p));

/// A connected client that records what it receives.
function connect(url) {
  const ws = new WebSocket(url.replace(/^http/, 'ws'), [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const got = { serverInfo: null, channels: [], services: [], messages: [], responses: [], failures: [], statuses: [] };
  client.on('serverInfo', (i) => { got.serverInfo = i; });
  client.on('advertise', (c) => got.channels.push(...c));
  client.on('advertiseServices', (s) => got.services.push(...s));
  client.on('message', (m) => got.messages.push({ ...m, at: Date.now() }));
  client.on('serviceCallResponse', (r) => got.responses.push(r));
  client.on('serviceCallFailure', (f) => got.failures.push(f));
  client.on('status', (s) => got.statuses.push(s));
  return { client, got, close: () => client.close() };
}

/// The client hands payloads over as DataViews.
const bytes = (dv) => new Uint8Array(dv.buffer, dv.byteOffset, dv.byteLength);

async function until(cond, ms = 30000, what = 'condition') {
  const t0 = Date.now();
  while (!cond()) {
    if (Date.now() - t0 > ms) throw new Error('timed out waiting for ' + what);
    await new Promise((r) => setTimeout(r, 20));
  }
}

function decoderFor(channel) {
  const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, 'base64'));
  return protobuf.Root.fromDescriptor(set).lookupType(channel.schemaName);
}

test('a Foxglove client subscribes, decodes the map and calls the query service', { skip: missing.length ? 'missing: ' + missing.join(', ') : false, timeout: 180000 }, async () => {
  const srv = await startServer(fa, map);
  try {
    const a = connect(srv.url);
    await until(() => a.got.serverInfo && a.got.channels.length >= 3 && a.got.services.length >= 1, 20000, 'advertisements');
    assert.ok(a.got.serverInfo.capabilities.includes('services'));
    const byTopic = Object.fromEntries(a.got.channels.map((c) => [c.topic, c]));
    for (const t of ['/map/mesh', '/tf', '/query/objects']) assert.ok(byTopic[t], `channel ${t}`);
    assert.equal(byTopic['/map/mesh'].schemaName, 'foxglove.SceneUpdate');
    assert.equal(byTopic['/map/mesh'].encoding, 'protobuf');
    const SceneUpdate = decoderFor(byTopic['/map/mesh']);
    const FrameTransforms = decoderFor(byTopic['/tf']);

    const meshSub = a.client.subscribe(byTopic['/map/mesh'].id);
    const tfSub = a.client.subscribe(byTopic['/tf'].id);
    const objSub = a.client.subscribe(byTopic['/query/objects'].id);
    await until(() => a.got.messages.some((m) => m.subscriptionId === tfSub), 30000, '/tf');
    const tf = FrameTransforms.toObject(FrameTransforms.decode(bytes(a.got.messages.find((m) => m.subscriptionId === tfSub).data)));
    assert.ok(tf.transforms.some((t) => t.parent_frame_id === 'world' && t.child_frame_id === 'submap_0'));
    await until(() => a.got.messages.some((m) => m.subscriptionId === meshSub), 60000, '/map/mesh');
    await new Promise((r) => setTimeout(r, 1000));  // the snapshot may come in several messages
    const ids = new Set();
    let triangles = 0;
    for (const m of a.got.messages.filter((x) => x.subscriptionId === meshSub)) {
      const u = SceneUpdate.decode(bytes(m.data));
      for (const e of u.entities) {
        assert.match(e.frame_id, /^submap_\d+$/);
        assert.match(e.id, /^s\d+\/-?\d+_-?\d+_-?\d+$/, 'one entity per block');
        ids.add(e.id);
        for (const t of e.triangles) {
          assert.equal(t.colors.length, t.points.length);
          triangles += t.indices.length / 3;
        }
      }
    }
    assert.ok(ids.size > 10, `${ids.size} block entities`);
    assert.ok(triangles > 1000, `${triangles} triangles`);

    // The query service (JSON), and its hits on /query/objects.
    const svc = a.got.services.find((s) => s.name === '/query');
    a.client.sendServiceCallRequest({ serviceId: svc.id, callId: 7, encoding: 'json', data: new TextEncoder().encode(JSON.stringify({ text: 'fire extinguisher', top: 3 })) });
    await until(() => a.got.responses.length > 0, 20000, 'the service reply');
    const reply = JSON.parse(new TextDecoder().decode(bytes(a.got.responses[0].data)));
    assert.equal(a.got.responses[0].callId, 7);
    assert.ok(reply.match && reply.top.length > 0, 'a hit');
    await until(() => a.got.messages.some((m) => m.subscriptionId === objSub), 20000, '/query/objects');
    const objects = SceneUpdate.decode(bytes(a.got.messages.filter((m) => m.subscriptionId === objSub).at(-1).data));
    assert.ok(objects.entities.length > 0 && objects.entities[0].cubes.length === 1 && objects.entities[0].texts.length === 1);
    // A bad call fails cleanly.
    a.client.sendServiceCallRequest({ serviceId: svc.id, callId: 8, encoding: 'json', data: new TextEncoder().encode('{"text": ""}') });
    await until(() => a.got.failures.length > 0, 20000, 'the failure');
    assert.equal(a.got.failures[0].callId, 8);

    // A late joiner: the whole map, timed from its subscription.
    const b = connect(srv.url);
    await until(() => b.got.channels.length >= 3, 20000, 'advertisements (late joiner)');
    const t0 = Date.now();
    const lateSub = b.client.subscribe(b.got.channels.find((c) => c.topic === '/map/mesh').id);
    let lateIds = new Set();
    await until(() => {
      for (const m of b.got.messages.splice(0)) if (m.subscriptionId === lateSub) for (const e of SceneUpdate.decode(bytes(m.data)).entities) lateIds.add(e.id);
      return lateIds.size >= ids.size;
    }, 60000, 'the late snapshot');
    console.log(JSON.stringify({ blocks: ids.size, triangles, late_joiner_snapshot_ms: Date.now() - t0 }));
    a.close();
    b.close();
  } finally {
    srv.proc.kill();
  }
});

test('the WebSocket side refuses what it must', { skip: missing.length ? 'missing: ' + missing.join(', ') : false, timeout: 120000 }, async () => {
  const srv = await startServer(fa, map);
  const wsUrl = srv.url.replace(/^http/, 'ws');
  const outcome = (ws) => new Promise((resolve) => {
    ws.on('unexpected-response', (req, res) => resolve({ status: res.statusCode }));
    ws.on('close', (code) => resolve({ code }));
    ws.on('error', () => {});
  });
  try {
    // A message over serve.ws_message_limit: closed with 1009 (message too big).
    const big = new WebSocket(wsUrl, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
    big.on('open', () => big.send('x'.repeat(200000)));
    assert.equal((await outcome(big)).code, 1009);
    // A foreign Origin (a web page elsewhere), and a missing subprotocol: refused before the upgrade.
    assert.equal((await outcome(new WebSocket(wsUrl, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], { origin: 'http://evil.example' }))).status, 403);
    assert.equal((await outcome(new WebSocket(wsUrl, ['something-else']))).status, 400);
    // Malformed JSON and unknown ops get a status message, and the connection stays usable.
    const c = connect(srv.url);
    await until(() => c.got.channels.length >= 3, 20000, 'advertisements');
    c.client.subscribe(999);
    await until(() => c.got.statuses.length > 0, 20000, 'a status for an unknown channel');
    c.close();
  } finally {
    srv.proc.kill();
  }
});
