// Times node-ar-drone 0.3.3's own AT encoder, two ways, as bench_at.py times ours:
//  - serialize: build a command with AtCommandCreator and serialize it with the sequence number
//    given (`creator.ref({fly: true}).serialize(seq)`), the string alone and then as Buffer bytes
//    (UdpControl converts it so before sending); ours: encode_command(Ref(takeoff=True), seq);
//  - udpcontrol: node's sequencer, UdpControl, as a client uses it per tick (`control.ref({fly:
//    true}); control.flush()`: it numbers, concatenates, converts to a Buffer and calls
//    socket.send, here a stub that only counts the bytes); ours: encoder.encode([Ref(...)]).
//    PCMD, REF and TICK (REF + PCMD in one datagram) only: UdpControl sends a CONFIG once and
//    then waits for the drone's ack.
// Usage: node node_encode_at.js NODE_PREFIX N WINDOW [TABLES_JSON]
// N calls per case are timed in windows of WINDOW calls; the best window is reported, so that time
// the process spent descheduled on a shared machine is not counted. Prints one JSON line per case:
// ns_per_call (the string, best window), buffer_ns_per_call (string then Buffer bytes),
// median_ns_per_call, udpcontrol_ns_per_call (PCMD, REF), wire.
'use strict';
const path = require('path');

const [prefix, nArg, windowArg, tablesArg] = process.argv.slice(2);
const control = path.resolve(prefix, 'node_modules', 'ar-drone', 'lib', 'control');
const AtCommandCreator = require(path.join(control, 'AtCommandCreator'));
const UdpControl = require(path.join(control, 'UdpControl'));
const n = Number(nArg);
const window = Math.max(1, Number(windowArg));
const creator = new AtCommandCreator();
const values = Array.from({ length: 1000 }, (_, i) => String(1000 + i));
// bench_at.py's tables (a JSON file): distinct CONFIG key/value pairs and PCMD values, the same
// inputs on both sides.
const tables = tablesArg ? JSON.parse(require('fs').readFileSync(tablesArg, 'utf8')) : null;
let sent = 0;
const udp = new UdpControl({ socket: { send(buffer, offset, length) { sent += length; } } });

// The same values as bench_at.py: roll 0.1, pitch -0.25, gaz 0, yaw 0.5 (node's aliases).
const pcmdArgs = { right: 0.1, back: -0.25, up: 0, clockwise: 0.5 };
const cases = {
  PCMD: (seq) => creator.pcmd(pcmdArgs).serialize(seq),
  REF: (seq) => creator.ref({ fly: true }).serialize(seq),
  CONFIG: (seq) => creator.config('general:navdata_demo', 'TRUE').serialize(seq),
  // A new value every call (bench_at.py's CONFIG_NEW: 1000 values, more than its intern cache holds).
  CONFIG_NEW: (seq) => creator.config('control:altitude_max', values[seq % values.length]).serialize(seq),
  // A control tick: REF then PCMD, one datagram (bench_at.py's TICK).
  TICK: (seq) => creator.ref({ fly: true }).serialize(seq) + creator.pcmd(pcmdArgs).serialize(seq + 1),
};
if (tables) {
  const keys = tables.config_keys;
  const vals = tables.config_values;
  const nPairs = keys.length;
  const pr = tables.pcmd_roll, pp = tables.pcmd_pitch, pg = tables.pcmd_gaz, py = tables.pcmd_yaw;
  const nPcmd = pr.length;
  // A CONFIG never sent before: a distinct key/value pair per call (bench_at.py's CONFIG_FIRST).
  cases.CONFIG_FIRST = (seq) => creator.config(keys[seq % nPairs], vals[seq % nPairs]).serialize(seq);
  // A PCMD with new values per call (bench_at.py's PCMD_NEW).
  cases.PCMD_NEW = (seq) => {
    const j = seq % nPcmd;
    return creator.pcmd({ right: pr[j], back: pp[j], up: pg[j], clockwise: py[j] }).serialize(seq);
  };
  // Node builds every REF afresh: its REF_NEW is its REF (ours builds one never seen before).
  cases.REF_NEW = cases.REF;
}
const sequencer = {
  PCMD: () => { udp.pcmd(pcmdArgs); udp.flush(); return 1; },
  REF: () => { udp.ref({ fly: true }); udp.flush(); return 1; },
  TICK: () => { udp.ref({ fly: true }); udp.pcmd(pcmdArgs); udp.flush(); return 1; },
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
  const row = {
    case: name,
    ns_per_call: str.best,
    median_ns_per_call: str.median,
    buffer_ns_per_call: buf.best,
    wire: fn(1),
    sink: str.sink + buf.sink,
  };
  if (sequencer[name]) {
    row.udpcontrol_ns_per_call = bestWindow(sequencer[name]).best;
    row.udpcontrol_bytes = sent;
  }
  console.log(JSON.stringify(row));
}
