// Open an MCAP file as Foxglove does: @mcap/core's indexed reader (the summary, the chunk and
// message indexes, CRCs checked), zstd chunks through @foxglove/wasm-zstd, each channel's
// messages decoded by its message encoding and checked against its JSON Schema's properties.
// Usage: node open_mcap.cjs FILE.mcap   ->  one JSON object on stdout (exit 0), or an error
// message on stderr (exit 1).
"use strict";
const fs = require("node:fs/promises");
const { McapIndexedReader } = require("@mcap/core");
const zstd = require("@foxglove/wasm-zstd");

const JSON_TYPES = {
  number: (v) => typeof v === "number",
  integer: (v) => Number.isInteger(v),
  string: (v) => typeof v === "string",
  boolean: (v) => typeof v === "boolean",
  null: (v) => v === null,
  object: (v) => typeof v === "object" && v !== null && !Array.isArray(v),
  array: (v) => Array.isArray(v),
};

function typeOk(value, spec) {
  if (!spec || spec.type === undefined) return true;
  const types = Array.isArray(spec.type) ? spec.type : [spec.type];
  return types.some((t) => JSON_TYPES[t] && JSON_TYPES[t](value));
}

async function main(path) {
  await zstd.isLoaded;
  const handle = await fs.open(path, "r");
  const size = (await handle.stat()).size;
  const readable = {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await handle.read(buf, 0, Number(length), Number(offset));
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, decompressedSize) => zstd.decompress(data, Number(decompressedSize)) },
  });
  const decoder = new TextDecoder();
  const channels = {};
  for (const [id, channel] of reader.channelsById) {
    const schema = reader.schemasById.get(channel.schemaId);
    if (channel.messageEncoding !== "json") throw new Error(`${channel.topic}: message encoding ${channel.messageEncoding}`);
    if (!schema || schema.encoding !== "jsonschema") throw new Error(`${channel.topic}: no JSON Schema`);
    channels[id] = { topic: channel.topic, schemaName: schema.name,
                     schema: JSON.parse(decoder.decode(schema.data)), messages: 0, badFields: 0,
                     firstLogTimeNs: null, lastLogTimeNs: null, numericFields: new Set() };
  }
  let previous = -1n;
  let ordered = true;
  for await (const message of reader.readMessages()) {
    const c = channels[message.channelId];
    const value = JSON.parse(decoder.decode(message.data));
    const props = c.schema.properties || {};
    for (const [key, v] of Object.entries(value)) {
      // A field the schema does not declare, or of another type than declared: Foxglove shows
      // it in the raw message but its message-path completion and plots do not know it.
      if (!(key in props) || !typeOk(v, props[key])) c.badFields += 1;
      if (typeof v === "number") c.numericFields.add(key);
    }
    if (message.logTime < previous) ordered = false;
    previous = message.logTime;
    c.messages += 1;
    if (c.firstLogTimeNs === null) c.firstLogTimeNs = message.logTime.toString();
    c.lastLogTimeNs = message.logTime.toString();
  }
  await handle.close();
  const out = {
    library: reader.header.library,
    profile: reader.header.profile,
    chunks: reader.chunkIndexes.length,
    compression: [...new Set(reader.chunkIndexes.map((c) => c.compression))],
    messageCount: Number(reader.statistics ? reader.statistics.messageCount : -1),
    ordered,
    topics: Object.values(channels).map((c) => ({
      topic: c.topic, schemaName: c.schemaName, messages: c.messages, badFields: c.badFields,
      firstLogTimeNs: c.firstLogTimeNs, lastLogTimeNs: c.lastLogTimeNs,
      numericFields: [...c.numericFields].sort(),
    })),
    metadata: [],
  };
  for (const index of reader.metadataIndexes) out.metadata.push(index.name);
  process.stdout.write(JSON.stringify(out) + "\n");
}

main(process.argv[2]).catch((err) => {
  process.stderr.write(`cannot open ${process.argv[2]}: ${err && err.message ? err.message : err}\n`);
  process.exit(1);
});
