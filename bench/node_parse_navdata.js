// Times node-ar-drone's parseNavdata on the bytes of each file given on the command line.
// Usage: node node_parse_navdata.js NODE_PREFIX N WINDOW FILE...
// N calls per file are timed in windows of WINDOW calls (as bench_navdata.py times Python); the
// best window is reported, so that time the process spent descheduled on a shared machine is not
// counted. Prints one JSON line per file: ns_per_call (best window) and median_ns_per_call.
'use strict';
const fs = require('fs');
const path = require('path');

const [prefix, nArg, windowArg, ...files] = process.argv.slice(2);
const parseNavdata = require(path.resolve(prefix, 'node_modules', 'ar-drone', 'lib', 'navdata', 'parseNavdata'));
const n = Number(nArg);
const window = Math.max(1, Number(windowArg));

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
  const perCall = [];
  for (let done = 0; done < n; done += window) {
    const t0 = process.hrtime.bigint();
    for (let i = 0; i < window; i++) sink += parseNavdata(buffer).sequenceNumber;
    const t1 = process.hrtime.bigint();
    perCall.push(Number(t1 - t0) / window);
  }
  perCall.sort((a, b) => a - b);
  console.log(
    JSON.stringify({
      file,
      ns_per_call: perCall[0],
      median_ns_per_call: perCall[Math.floor(perCall.length / 2)],
      sequence: result.sequenceNumber,
      sink,
    }),
  );
}
