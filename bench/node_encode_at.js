// Times node-ar-drone 0.3.3's own AT encoder: build a command with AtCommandCreator and serialize
// it with a sequence number, as a client does per control tick.
// Usage: node node_encode_at.js NODE_PREFIX N WINDOW
// N calls per case are timed in windows of WINDOW calls (as bench_at.py times Python); the best
// window is reported, so that time the process spent descheduled on a shared machine is not
// counted. Prints one JSON line per case: ns_per_call (the string, best window),
// buffer_ns_per_call (string then Buffer bytes, as UdpControl sends it), median_ns_per_call, wire.
'use strict';
const path = require('path');

const [prefix, nArg, windowArg] = process.argv.slice(2);
const AtCommandCreator = require(path.resolve(prefix, 'node_modules', 'ar-drone', 'lib', 'control', 'AtCommandCreator'));
const n = Number(nArg);
const window = Math.max(1, Number(windowArg));
const creator = new AtCommandCreator();
const values = Array.from({ length: 1000 }, (_, i) => String(1000 + i));

// The same values as bench_at.py: roll 0.1, pitch -0.25, gaz 0, yaw 0.5 (node's aliases).
const cases = {
  PCMD: (seq) => creator.pcmd({ right: 0.1, back: -0.25, up: 0, clockwise: 0.5 }).serialize(seq),
  REF: (seq) => creator.ref({ fly: true }).serialize(seq),
  CONFIG: (seq) => creator.config('general:navdata_demo', 'TRUE').serialize(seq),
  // A new value every call (bench_at.py's CONFIG_NEW: 1000 values, more than its intern cache holds).
  CONFIG_NEW: (seq) => creator.config('control:altitude_max', values[seq % values.length]).serialize(seq),
};

function bestWindow(fn) {
  let sink = 0;
  for (let i = 0; i < Math.min(n, 2000); i++) sink += fn(i).length; // let the JIT settle
  const perCall = [];
  for (let done = 0; done < n; done += window) {
    const t0 = process.hrtime.bigint();
    for (let i = 0; i < window; i++) sink += fn(done + i).length;
    const t1 = process.hrtime.bigint();
    perCall.push(Number(t1 - t0) / window);
  }
  perCall.sort((a, b) => a - b);
  return { best: perCall[0], median: perCall[Math.floor(perCall.length / 2)], sink };
}

for (const [name, fn] of Object.entries(cases)) {
  const str = bestWindow(fn);
  const buf = bestWindow((seq) => Buffer.from(fn(seq)));
  console.log(
    JSON.stringify({
      case: name,
      ns_per_call: str.best,
      median_ns_per_call: str.median,
      buffer_ns_per_call: buf.best,
      wire: fn(1),
      sink: str.sink + buf.sink,
    }),
  );
}
