// A live view's client made of the official Foxglove WebSocket client library
// (@foxglove/ws-protocol) over the `ws` WebSocket, offering one subprotocol:
//
//   node tests/js/live-view-client.mjs ws://127.0.0.1:8765 foxglove.websocket.v1
//
// It waits for the server's info and the advertisement of the channels, subscribes to
// /scene, and exits 0 once it has received at least 3 scene messages (checked to be
// JSON scenes with entities) and at least one time message; it prints one JSON line
// of what it saw (the negotiated subprotocol, the channels with their schemas, the
// counts). It exits 1 naming what is missing on an error, a closed connection or after
// 30 s.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, subprotocol] = process.argv.slice(2);
if (!url || !subprotocol) {
  console.error("usage: live-view-client.mjs WS_URL SUBPROTOCOL");
  process.exit(2);
}

const seen = { subprotocol: null, serverInfo: null, channels: {}, scene: 0, time: 0, lastTime: null };
const ws = new WebSocket(url, [subprotocol]);
const client = new FoxgloveClient({ ws });
let sceneSub = null;
const decoder = new TextDecoder();

function finish(code, why) {
  if (why) console.error(`live-view-client: ${why}`);
  console.log(JSON.stringify(seen));
  clearTimeout(timer);
  client.close();
  process.exitCode = code;
  // the socket's close handshake may wait for the server: do not wait for it
  setTimeout(() => process.exit(code), 200).unref();
}
const timer = setTimeout(
  () => finish(1, `after 30 s: serverInfo ${!!seen.serverInfo}, ${seen.scene} scene messages, ${seen.time} time messages`),
  30000,
);

ws.on("upgrade", (res) => {
  seen.subprotocol = res.headers["sec-websocket-protocol"] ?? null;
});
client.on("error", (e) => finish(1, `error: ${e?.message ?? e}`));
client.on("close", (e) => {
  if (process.exitCode === undefined) finish(1, `closed by the server (code ${e?.code})`);
});
client.on("serverInfo", (info) => {
  seen.serverInfo = { name: info.name, capabilities: info.capabilities };
});
client.on("advertise", (channels) => {
  for (const c of channels) {
    seen.channels[c.topic] = {
      encoding: c.encoding,
      schemaName: c.schemaName,
      schemaEncoding: c.schemaEncoding,
      schemaBytes: c.schema.length,
    };
    if (c.topic === "/scene" && sceneSub === null) sceneSub = client.subscribe(c.id);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  if (subscriptionId !== sceneSub) return finish(1, `a message of subscription ${subscriptionId}, not /scene's ${sceneSub}`);
  const scene = JSON.parse(decoder.decode(data));
  if (!Array.isArray(scene.entities) || scene.entities.length === 0) return finish(1, `a scene without entities: ${JSON.stringify(scene).slice(0, 200)}`);
  seen.scene += 1;
  check();
});
client.on("time", ({ timestamp }) => {
  seen.time += 1;
  seen.lastTime = timestamp.toString();
  check();
});
function check() {
  if (seen.serverInfo && seen.scene >= 3 && seen.time >= 1 && process.exitCode === undefined) finish(0);
}
