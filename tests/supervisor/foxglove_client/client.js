// A Foxglove WebSocket client for the live-view test: @foxglove/ws-protocol's
// FoxgloveClient on a `ws` socket, as Foxglove's own app connects.
//
// usage: node client.js URL SUBPROTOCOL TIMEOUT_S TOPIC...
// Connects with SUBPROTOCOL, subscribes to every advertised channel and decodes the first
// message of each: json channels with JSON.parse, protobuf channels with the schema the
// server advertised (a FileDescriptorSet, decoded by protobufjs). Prints one JSON line per
// event ("open", "channel", "message", "done"/"timeout", "error"/"close"), exits 0 once
// every TOPIC has one decoded message, 1 on a connection error, 3 on timeout.
"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

const [url, subprotocol, timeoutS, ...topics] = process.argv.slice(2);
const out = (obj) => process.stdout.write(JSON.stringify(obj) + "\n");

const ws = new WebSocket(url, [subprotocol]);
ws.on("unexpected-response", (_req, res) => {
  out({ event: "error", status: res.statusCode, error: `HTTP ${res.statusCode}` });
  process.exit(1);
});
const client = new FoxgloveClient({ ws });
const channels = new Map(); // subscription id -> { channel, decode }
const decoded = new Map(); // topic -> decoded message

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (view) => JSON.parse(text.decode(view));
  }
  if (channel.encoding === "protobuf" && channel.schemaEncoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, "base64"));
    const type = protobuf.Root.fromDescriptor(set).lookupType(channel.schemaName);
    return (view) => {
      const bytes = new Uint8Array(view.buffer, view.byteOffset, view.byteLength);
      return type.toObject(type.decode(bytes), { longs: Number, defaults: true });
    };
  }
  return null;
}

client.on("open", () => out({ event: "open", protocol: ws.protocol }));
client.on("error", (err) => {
  out({ event: "error", error: String(err && err.message ? err.message : err) });
  process.exit(1);
});
client.on("close", (ev) => out({ event: "close", code: ev && ev.code }));
client.on("advertise", (advertised) => {
  for (const channel of advertised) {
    out({ event: "channel", topic: channel.topic, encoding: channel.encoding,
          schemaName: channel.schemaName, schemaEncoding: channel.schemaEncoding });
    const decode = decoderFor(channel);
    if (decode === null) continue;
    channels.set(client.subscribe(channel.id), { channel, decode });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const entry = channels.get(subscriptionId);
  if (entry === undefined || decoded.has(entry.channel.topic)) return;
  const message = entry.decode(data);
  decoded.set(entry.channel.topic, message);
  out({ event: "message", topic: entry.channel.topic, schemaName: entry.channel.schemaName,
        logTime: String(timestamp), message });
  if (topics.every((t) => decoded.has(t))) {
    out({ event: "done", topics: [...decoded.keys()] });
    client.close();
    process.exit(0);
  }
});

setTimeout(() => {
  out({ event: "timeout", missing: topics.filter((t) => !decoded.has(t)) });
  process.exit(3);
}, Number(timeoutS) * 1000);
