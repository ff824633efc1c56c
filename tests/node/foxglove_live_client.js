// A Foxglove WebSocket viewer for the live-view tests, built on Foxglove's own client
// (@foxglove/ws-protocol) over the `ws` package: it
// subscribes to every channel the server advertises, decodes every message by its channel's
// encoding (JSON; protobuf through the channel's FileDescriptorSet with protobufjs, as the
// Foxglove app does) and, at the server's /live/end message (or when the server closes the
// connection), prints what it saw as JSON.
//
//   node foxglove_live_client.js ws://127.0.0.1:8765 DEADLINE_S

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

const [url, deadlineText] = process.argv.slice(2);
// The Foxglove SDK (the `foxglove` crate, 0.30) names the protocol `foxglove.sdk.v1`; its
// messages are those of `foxglove.websocket.v1`, the name this client library was written for
// (FoxgloveClient.SUPPORTED_SUBPROTOCOL), which the SDK's server no longer accepts.
const SUBPROTOCOL = "foxglove.sdk.v1";
const channels = new Map(); // channel id -> { topic, encoding, schemaName, schemaEncoding, decode }
const bySubscription = new Map(); // subscription id -> channel id
const counts = {};
const firstMessage = {};
const lastMessage = {};
const decodeErrors = [];
let serverName = null;

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (bytes) => JSON.parse(text.decode(bytes));
  }
  if (channel.encoding === "protobuf" && channel.schemaEncoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, "base64"));
    const root = protobuf.Root.fromDescriptor(set);
    const type = root.lookupType(channel.schemaName);
    return (bytes) => type.toObject(type.decode(bytes), { longs: Number, defaults: true });
  }
  throw new Error(`${channel.topic}: no decoder for ${channel.encoding}/${channel.schemaEncoding}`);
}

function finish(code) {
  const out = {
    server: serverName,
    channels: [...channels.values()].map(({ topic, encoding, schemaName, schemaEncoding }) => ({
      topic, encoding, schemaName, schemaEncoding,
    })),
    counts,
    first: firstMessage,
    last: lastMessage,
    decodeErrors: decodeErrors.slice(0, 20),
  };
  process.stdout.write(JSON.stringify(out) + "\n");
  process.exit(code);
}

const client = new FoxgloveClient({ ws: new WebSocket(url, [SUBPROTOCOL]) });
client.on("serverInfo", (info) => { serverName = info.name; });
client.on("advertise", (advertised) => {
  for (const channel of advertised) {
    let decode;
    try {
      decode = decoderFor(channel);
    } catch (error) {
      decodeErrors.push(String(error));
      continue;
    }
    channels.set(channel.id, { ...channel, decode });
    bySubscription.set(client.subscribe(channel.id), channel.id);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const channel = channels.get(bySubscription.get(subscriptionId));
  if (!channel) return;
  // The server's last message: everything before it has arrived (a viewer's messages come in
  // order), so the viewer may go.
  if (channel.topic === "/live/end") {
    client.close();
    finish(0);
    return;
  }
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  try {
    const message = channel.decode(bytes);
    counts[channel.topic] = (counts[channel.topic] || 0) + 1;
    const seen = { log_time_ns: Number(timestamp), message };
    if (!(channel.topic in firstMessage)) firstMessage[channel.topic] = seen;
    lastMessage[channel.topic] = seen;
  } catch (error) {
    decodeErrors.push(`${channel.topic}: ${error}`);
  }
});
client.on("error", (error) => { decodeErrors.push(`connection: ${error}`); });
client.on("close", () => finish(0));
setTimeout(() => { decodeErrors.push("deadline passed before the server closed"); finish(1); },
  Number(deadlineText) * 1000);
