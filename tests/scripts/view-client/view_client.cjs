// Connects to a Foxglove WebSocket server (`pendulum live --view`) with
// Foxglove's own client library, subscribes to the image, estimate and
// command topics, and prints one JSON object: for each topic, the messages'
// log times (ns, from the server) and their own stamps (the image header's
// stamp; the JSON messages' `t`), and how long after each image its
// frame's estimate arrived.
//
// usage: node view_client.cjs PORT COUNT   (COUNT messages of each topic)
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { WebSocket } = require("ws");

const [port, count] = [process.argv[2], Number(process.argv[3] || 20)];
const TOPICS = ["/camera/image", "/pendulum/estimate", "/cart/command"];

// protobuf: a varint at `pos`, as [value, next position]
function varint(bytes, pos) {
  let v = 0n;
  let shift = 0n;
  for (;;) {
    const b = bytes[pos++];
    v |= BigInt(b & 0x7f) << shift;
    if (b < 0x80) return [v, pos];
    shift += 7n;
  }
}

// foxglove.CompressedImage: field 1 is the google.protobuf.Timestamp
// {1: seconds, 2: nanos}; returns its time in ns, or null
function imageStampNs(bytes) {
  let pos = 0;
  while (pos < bytes.length) {
    let key;
    [key, pos] = varint(bytes, pos);
    const [field, wire] = [Number(key >> 3n), Number(key & 7n)];
    if (wire === 0) { [, pos] = varint(bytes, pos); continue; }
    if (wire === 1) { pos += 8; continue; }
    if (wire === 5) { pos += 4; continue; }
    if (wire !== 2) return null;
    let len;
    [len, pos] = varint(bytes, pos);
    const end = pos + Number(len);
    if (field === 1) {
      let [sec, nsec, p] = [0n, 0n, pos];
      while (p < end) {
        let k;
        [k, p] = varint(bytes, p);
        let v;
        [v, p] = varint(bytes, p);
        if (k >> 3n === 1n) sec = v;
        if (k >> 3n === 2n) nsec = v;
      }
      return (sec * 1000000000n + nsec).toString();
    }
    pos = end;
  }
  return null;
}

const got = Object.fromEntries(TOPICS.map((t) => [t, []]));
const subs = new Map();
// the foxglove crate (0.30) negotiates only `foxglove.sdk.v1` (and v1.1),
// the same protocol as the library's `foxglove.websocket.v1`, under the
// SDK's name: the client offers both, as the Foxglove app does
const ws = new WebSocket(`ws://127.0.0.1:${port}`, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const fail = (why) => { process.stderr.write(`view_client: ${why}\n`); process.exit(1); };
const timer = setTimeout(() => fail(`timed out; got ${TOPICS.map((t) => `${t}: ${got[t].length}`).join(", ")}`), 60000);

client.on("error", (e) => fail(`client error: ${e && e.message ? e.message : e}`));
client.on("close", () => fail(`the server closed the connection; got ${TOPICS.map((t) => `${t}: ${got[t].length}`).join(", ")}`));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    if (TOPICS.includes(ch.topic)) subs.set(client.subscribe(ch.id), ch);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = subs.get(subscriptionId);
  if (!ch) return;
  const recv_ms = performance.timeOrigin + performance.now();
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  const m = { log_time_ns: timestamp.toString(), recv_ms, encoding: ch.encoding, schema: ch.schemaName };
  if (ch.topic === "/camera/image") {
    m.stamp_ns = imageStampNs(bytes);
  } else {
    const json = JSON.parse(new TextDecoder().decode(bytes));
    m.t = json.t;
    m.valid = json.valid;
  }
  if (got[ch.topic].length < count) got[ch.topic].push(m);
  if (TOPICS.every((t) => got[t].length >= count)) {
    clearTimeout(timer);
    // the estimate published right after each image: its arrival delay
    const images = got["/camera/image"];
    const delays = [];
    for (const e of got["/pendulum/estimate"]) {
      const before = images.filter((i) => i.recv_ms <= e.recv_ms).pop();
      if (before) delays.push(e.recv_ms - before.recv_ms);
    }
    delays.sort((a, b) => a - b);
    const p50 = delays.length ? delays[Math.floor(delays.length / 2)] : null;
    process.stdout.write(JSON.stringify({ topics: got, estimate_after_image_ms_p50: p50, library: "@foxglove/ws-protocol" }) + "\n");
    client.close();
    process.exit(0);
  }
});
