// The official Foxglove WebSocket client library (@foxglove/ws-protocol 0.8, which offers only the
// subprotocol foxglove.websocket.v1) against a live view: subscribes to every advertised channel and
// prints one JSON line once every TOPIC named has a message (exit 0), or when the connection is refused,
// closed or times out (exit 1).
//
//   node tests/node/ws_protocol_client.js ws://127.0.0.1:8765 SECONDS TOPIC...
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, seconds, ...want] = process.argv.slice(2);
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const bySubscription = new Map();
const counts = {};
const first = {};
const errors = [];
let serverInfo = null;

function finish(code, why) {
  console.log(JSON.stringify({ subprotocol: ws.protocol, serverInfo, counts, first, errors, why }));
  process.exit(code);
}

client.on("serverInfo", (info) => (serverInfo = info));
client.on("advertise", (channels) => {
  for (const ch of channels) bySubscription.set(client.subscribe(ch.id), ch.topic);
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = bySubscription.get(subscriptionId);
  counts[topic] = (counts[topic] || 0) + 1;
  if (!(topic in first)) {
    const msg = JSON.parse(new TextDecoder().decode(data));
    if (typeof msg.data === "string") msg.data = msg.data.length; // an image's base64: its length only
    first[topic] = { logTime: String(timestamp), msg };
  }
  if (want.every((t) => counts[t])) finish(0, "done");
});
client.on("error", (e) => errors.push(String((e && e.message) || e)));
client.on("close", (e) => finish(1, `closed ${e.code} ${e.reason}`));
ws.on("unexpected-response", (_req, res) => finish(1, `HTTP ${res.statusCode}`));
setTimeout(() => finish(1, "timeout"), Number(seconds) * 1000);
