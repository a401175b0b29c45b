// An independent reader of swarm's recordings: reads run.mcap with the official MCAP
// reader (@mcap/core, chunks decompressed by @mcap/support) and validates every message
// of every channel whose schema is a Foxglove one (`foxglove.*`) against Foxglove's own
// JSON Schemas (@foxglove/schemas), and every JSON message of the other channels against
// the schema the file itself carries:
//
//   node tests/js/check-mcap.mjs runs/<run>/run.mcap
//
// Prints one line per channel (topic, schema, messages, invalid) and a closing line
// "check-mcap: N messages valid, N invalid"; exits 1 on any invalid message, any channel whose
// encoding is not JSON with a JSON Schema, a foxglove.* schema that @foxglove/schemas
// does not have, or a file with no foxglove.* message at all; 2 on bad usage.
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import * as foxgloveSchemas from "@foxglove/schemas/jsonschema.js";
import Ajv2020 from "ajv/dist/2020.js";

const file = process.argv[2];
if (!file) {
  console.error("usage: check-mcap.mjs RUN.mcap");
  process.exit(2);
}
// (the file's own schemas are of draft 2020-12; Foxglove's name no draft)
const ajv = new Ajv2020({ strict: false, allErrors: false });
const reader = new McapStreamReader({ decompressHandlers: await loadDecompressHandlers(), validateCrcs: true });
reader.append(readFileSync(file));

const schemas = new Map();
const channels = new Map();
const problems = [];
const decoder = new TextDecoder();
let footer = false;
for (let rec; (rec = reader.nextRecord()); ) {
  if (rec.type === "Schema") schemas.set(rec.id, rec);
  else if (rec.type === "Channel") {
    // (the summary section repeats every channel record)
    const known = channels.get(rec.id);
    if (known) {
      if (known.topic !== rec.topic) problems.push(`channel ${rec.id} is ${known.topic} and ${rec.topic}`);
      continue;
    }
    const schema = schemas.get(rec.schemaId);
    if (!schema) {
      problems.push(`${rec.topic}: schema ${rec.schemaId} not in the file before its channel`);
      continue;
    }
    const ch = { topic: rec.topic, schemaName: schema.name, messages: 0, invalid: 0, validate: null, source: "" };
    if (rec.messageEncoding !== "json" || schema.encoding !== "jsonschema") {
      problems.push(`${rec.topic}: encoding ${rec.messageEncoding} with schema encoding ${schema.encoding}, not json with jsonschema`);
    } else if (schema.name.startsWith("foxglove.")) {
      const official = foxgloveSchemas[schema.name.slice("foxglove.".length)];
      if (!official) problems.push(`${rec.topic}: ${schema.name} is not one of @foxglove/schemas' JSON Schemas`);
      else {
        ch.validate = ajv.compile(official);
        ch.source = "@foxglove/schemas";
      }
    } else {
      ch.validate = ajv.compile(JSON.parse(decoder.decode(schema.data)));
      ch.source = "the file's schema";
    }
    channels.set(rec.id, ch);
  } else if (rec.type === "Message") {
    const ch = channels.get(rec.channelId);
    if (!ch) {
      problems.push(`a message of unknown channel ${rec.channelId}`);
      continue;
    }
    ch.messages += 1;
    if (!ch.validate) continue;
    let value;
    try {
      value = JSON.parse(decoder.decode(rec.data));
    } catch (e) {
      ch.invalid += 1;
      if (ch.invalid <= 3) problems.push(`${ch.topic} at ${rec.logTime} ns: not JSON (${e.message})`);
      continue;
    }
    if (!ch.validate(value)) {
      ch.invalid += 1;
      if (ch.invalid <= 3) problems.push(`${ch.topic} at ${rec.logTime} ns: ${ajv.errorsText(ch.validate.errors)}`);
    }
  } else if (rec.type === "Footer") footer = true;
}
if (!reader.done()) problems.push("the file ends inside a record");
if (!footer) problems.push("no footer: the file is not a finished recording");

let passed = 0;
let failed = 0;
let foxglove = 0;
for (const ch of channels.values()) {
  console.log(`${ch.topic}\t${ch.schemaName}\t${ch.messages} messages\t${ch.invalid} invalid\t(${ch.source || "not checked"})`);
  if (!ch.validate) continue;
  failed += ch.invalid;
  passed += ch.messages - ch.invalid;
  if (ch.schemaName.startsWith("foxglove.")) foxglove += ch.messages;
}
if (foxglove === 0) problems.push("no message on any foxglove.* channel");
for (const p of problems) console.error(`check-mcap: ${p}`);
console.log(`check-mcap: ${foxglove} messages on foxglove.* channels`);
console.log(`check-mcap: ${passed} messages valid, ${failed} invalid`);
process.exit(problems.length === 0 && failed === 0 ? 0 : 1);
