// Read an MCAP recording as the Foxglove app does: @mcap/core's indexed reader (the summary's
// CRC, every chunk's CRC, every message found through its chunk's message index), LZ4 and zstd
// chunks through Foxglove's wasm decompressors, and every message decoded with protobufjs from
// the FileDescriptorSet its schema record carries.
//
//   node mcap_read.js FILE            → JSON on stdout: topics with schema and count, decode errors
//   node mcap_read.js FILE --stream   → the same through @mcap/core's streaming reader, which
//                                       is how a file without a summary (a killed writer's) is
//                                       read: as far as it goes, and whether it was complete
"use strict";

const fs = require("fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");
const decompressLZ4 = require("@foxglove/wasm-lz4");
const zstd = require("@foxglove/wasm-zstd");

const decompressHandlers = {
  lz4: (bytes, decompressedSize) => decompressLZ4(bytes, Number(decompressedSize)),
  zstd: (bytes, decompressedSize) => zstd.decompress(bytes, Number(decompressedSize)),
};

/** Decodes each message with protobufjs from its schema, and tallies it by topic. */
class Tally {
  constructor() {
    this.types = new Map();
    this.topics = {};
    this.decodeErrors = [];
    this.messages = 0;
  }

  add(channel, schema, message) {
    let type = this.types.get(schema.id);
    if (type === undefined) {
      const set = descriptor.FileDescriptorSet.decode(schema.data);
      type = protobuf.Root.fromDescriptor(set).lookupType(schema.name);
      this.types.set(schema.id, type);
    }
    try {
      type.decode(message.data);
    } catch (error) {
      if (this.decodeErrors.length < 10) this.decodeErrors.push(`${channel.topic} #${message.sequence}: ${error.message}`);
    }
    const entry = (this.topics[channel.topic] ??= { schema: schema.name, encoding: channel.messageEncoding, count: 0 });
    entry.count += 1;
    this.messages += 1;
  }
}

async function stream(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  const schemas = new Map();
  const channels = new Map();
  const tally = new Tally();
  let error = null;
  try {
    for await (const bytes of fs.createReadStream(path, { highWaterMark: 1 << 20 })) {
      reader.append(bytes);
      for (let record; (record = reader.nextRecord()); ) {
        if (record.type === "Schema") schemas.set(record.id, record);
        else if (record.type === "Channel") channels.set(record.id, record);
        else if (record.type === "Message") {
          const channel = channels.get(record.channelId);
          tally.add(channel, schemas.get(channel.schemaId), record);
        }
      }
    }
  } catch (caught) {
    error = caught.message;
  }
  const { topics, decodeErrors, messages } = tally;
  console.log(JSON.stringify({ complete: reader.done(), error, messages, topics, decodeErrors }));
}

async function main(path) {
  await decompressLZ4.isLoaded;
  await zstd.isLoaded;
  if (process.argv[3] === "--stream") return stream(path);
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
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const tally = new Tally();
  for await (const message of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(message.channelId);
    tally.add(channel, reader.schemasById.get(channel.schemaId), message);
  }
  await file.close();
  const { topics, decodeErrors, messages } = tally;
  const compressions = [...new Set(reader.chunkIndexes.map((chunk) => chunk.compression))];
  console.log(JSON.stringify({ library: reader.header.library, chunks: reader.chunkIndexes.length, compressions, messages, topics, decodeErrors }));
}

main(process.argv[2]).catch((error) => {
  console.error(`${process.argv[2]}: ${error.stack ?? error}`);
  process.exit(1);
});
