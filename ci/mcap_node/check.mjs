// Reads an MCAP rollout with @mcap/core's indexed reader (chunk decompression from
// @mcap/support), as Foxglove does, and prints each topic with its schema, encoding and
// message count; exits 1 on a read error or when a topic the shipped layout shows is missing
// or empty.
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import { open } from "node:fs/promises";

const path = process.argv[2];
const handle = await open(path, "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await handle.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: await loadDecompressHandlers() });
const counts = new Map();
for await (const msg of reader.readMessages()) {
  counts.set(msg.channelId, (counts.get(msg.channelId) ?? 0) + 1);
}
for (const [id, ch] of reader.channelsById) {
  const schema = reader.schemasById.get(ch.schemaId);
  console.log(`${ch.topic}\t${schema?.name}\t${ch.messageEncoding}\t${counts.get(id) ?? 0}`);
}
await handle.close();
const required = ["/camera/image", "/camera/annotations", "/camera/calibration", "/tf", "/scene",
  "/servo/error", "/servo/twist", "/policy/mix", "/servo/gain"];
const present = new Map([...reader.channelsById].map(([id, ch]) => [ch.topic, counts.get(id) ?? 0]));
const missing = required.filter((topic) => !(present.get(topic) > 0));
if (missing.length) {
  console.error(`${path}: no messages on ${missing.join(", ")}`);
  process.exit(1);
}
