// A client of the published Foxglove WebSocket protocol, `@foxglove/ws-protocol`'s own
// FoxgloveClient (it offers only `foxglove.websocket.v1`), against `xneck run --live`: it
// subscribes to every advertised channel and decodes every message until the server closes;
// each channel must carry messages, each a JSON object whose keys its advertised JSON schema
// lists, its log time its `sim_time_s`.
//
// usage: node live_client.js ws://HOST:PORT   (NODE_PATH: the folder npm installed into)
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const url = process.argv[2];
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const channels = new Map(); // subscription id -> { channel, properties, count }
const decoder = new TextDecoder();
let serverInfo = null;
let failure = null;

function fail(what) {
  failure = failure ?? what;
  client.close();
}

client.on("serverInfo", (info) => {
  serverInfo = info;
});
client.on("advertise", (advertised) => {
  for (const channel of advertised) {
    if (channel.encoding !== "json" || channel.schemaEncoding !== "jsonschema") {
      return fail(`${channel.topic}: encoding ${channel.encoding}, schema ${channel.schemaEncoding}`);
    }
    const properties = Object.keys(JSON.parse(channel.schema).properties ?? {});
    channels.set(client.subscribe(channel.id), { channel, properties, count: 0 });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const entry = channels.get(subscriptionId);
  if (!entry) return fail(`a message for subscription ${subscriptionId}, which was never made`);
  const message = JSON.parse(decoder.decode(data));
  const topic = entry.channel.topic;
  const unknown = Object.keys(message).filter((k) => !entry.properties.includes(k));
  if (unknown.length > 0) return fail(`${topic}: keys ${unknown} not in its schema`);
  if (typeof message.sim_time_s !== "number") return fail(`${topic}: no sim_time_s in ${JSON.stringify(message)}`);
  if (Math.abs(Number(timestamp) - message.sim_time_s * 1e9) > 1) {
    return fail(`${topic}: log time ${timestamp} ns, sim_time_s ${message.sim_time_s}`);
  }
  entry.count += 1;
});
client.on("error", (error) => fail(`${error}`));
client.on("close", () => {
  if (!failure && serverInfo === null) failure = "no serverInfo";
  if (!failure && channels.size === 0) failure = "no channel advertised";
  for (const { channel, count } of channels.values()) {
    if (!failure && count === 0) failure = `${channel.topic}: no message`;
  }
  if (failure) {
    console.error(`@foxglove/ws-protocol client: ${failure}`);
    process.exit(1);
  }
  const counts = [...channels.values()].map(({ channel, count }) => `${channel.topic} ${count}`);
  console.log(`@foxglove/ws-protocol client (${ws.protocol}), server ${serverInfo.name}: ${counts.join(", ")}`);
  process.exit(0);
});
