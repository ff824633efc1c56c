// Read an MCAP recording as the Foxglove app does: @mcap/core's indexed reader (the summary's
// CRC, every chunk's CRC, every message found through its chunk's message index), LZ4 and zstd
// chunks through Foxglove's wasm decompressors, and every message decoded with protobufjs from
// the FileDescriptorSet its schema record carries.
//
//   node mcap_read.js FILE   → JSON on stdout: topics with schema and count, decode errors
"use strict";

const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");
const decompressLZ4 = require("@foxglove/wasm-lz4");
const zstd = require("@foxglove/wasm-zstd");

async function main(path) {
  await decompressLZ4.isLoaded;
  await zstd.isLoaded;
  const file = await fs.promises.open(path, "r");
  const size = BigInt((await file.stat()).size);
  const readable = {
    size: async () => size,
    read: async (offset, length) => {
      const bytes = Buffer.alloc(Number(length));
      const { bytesRead } = await file.read(bytes, 0, Number(length), Number(offset));
      if (bytesRead !== Number(length)) throw new Error(`read ${bytesRead} of ${length} bytes at ${offset}`);
      return bytes;
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: {
      lz4: (bytes, decompressedSize) => decompressLZ4(bytes, Number(decompressedSize)),
      zstd: (bytes, decompressedSize) => zstd.decompress(bytes, Number(decompressedSize)),
    },
  });
  const types = new Map();
  const topics = {};
  const decodeErrors = [];
  let messages = 0;
  for await (const message of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(message.channelId);
    const schema = reader.schemasById.get(channel.schemaId);
    let type = types.get(schema.id);
    if (type === undefined) {
      const set = descriptor.FileDescriptorSet.decode(schema.data);
      type = protobuf.Root.fromDescriptor(set).lookupType(schema.name);
      types.set(schema.id, type);
    }
    try {
      type.decode(message.data);
    } catch (error) {
      if (decodeErrors.length < 10) decodeErrors.push(`${channel.topic} #${message.sequence}: ${error.message}`);
    }
    const entry = (topics[channel.topic] ??= { schema: schema.name, encoding: channel.messageEncoding, count: 0 });
    entry.count += 1;
    messages += 1;
  }
  await file.close();
  const compressions = [...new Set(reader.chunkIndexes.map((chunk) => chunk.compression))];
  console.log(JSON.stringify({ library: reader.header.library, chunks: reader.chunkIndexes.length, compressions, messages, topics, decodeErrors }));
}

main(process.argv[2]).catch((error) => {
  console.error(`${process.argv[2]}: ${error.stack ?? error}`);
  process.exit(1);
});
