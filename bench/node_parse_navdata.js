// Times node-ar-drone's parseNavdata on the bytes of each file given on the command line.
// Usage: node node_parse_navdata.js NODE_PREFIX N FILE... ; prints one JSON line per file.
'use strict';
const fs = require('fs');
const path = require('path');

const [prefix, nArg, ...files] = process.argv.slice(2);
const parseNavdata = require(path.join(prefix, 'node_modules', 'ar-drone', 'lib', 'navdata', 'parseNavdata'));
const n = Number(nArg);

for (const file of files) {
  const buffer = fs.readFileSync(file);
  let result;
  try {
    result = parseNavdata(buffer); // once outside the timing: a throw is reported, not timed
  } catch (err) {
    console.log(JSON.stringify({ file, error: String(err.message || err) }));
    continue;
  }
  for (let i = 0; i < Math.min(n, 2000); i++) parseNavdata(buffer); // let the JIT settle
  let sink = 0;
  const t0 = process.hrtime.bigint();
  for (let i = 0; i < n; i++) sink += parseNavdata(buffer).sequenceNumber;
  const t1 = process.hrtime.bigint();
  console.log(JSON.stringify({ file, ns_per_call: Number(t1 - t0) / n, sequence: result.sequenceNumber, sink }));
}
