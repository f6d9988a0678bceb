// Drive the emulator with node-ar-drone (npm ar-drone 0.3.3): take off, fly forward, hover, land.
// Usage: node node_fly.js NAVDATA_PORT AT_PORT   (the emulator on 127.0.0.1)
// Prints one JSON object per line: {"event": ...} for the client's state events and
// {"navdata": {...}} samples, then {"done": true}. Exits 1 on timeout.
'use strict';
const path = require('path');
const modules = process.env.AR_DRONE_MODULES || path.join(__dirname, '..', '..', '.peers', 'node', 'node_modules');
const arDrone = require(path.join(modules, 'ar-drone'));

const navPort = parseInt(process.argv[2], 10);
const atPort = parseInt(process.argv[3], 10);
const ip = '127.0.0.1';
// node-ar-drone shares one `port` option between AT and navdata; give each its own stream.
const client = new arDrone.Client({
  ip: ip,
  udpControl: new arDrone.Client.UdpControl({ ip: ip, port: atPort }),
  udpNavdataStream: new arDrone.Client.UdpNavdataStream({ ip: ip, port: navPort }),
});

const out = (obj) => process.stdout.write(JSON.stringify(obj) + '\n');
const timer = setTimeout(() => { out({ error: 'timeout' }); process.exit(1); }, 40000);

['takeoff', 'hovering', 'flying', 'landing', 'landed'].forEach((e) => client.on(e, () => out({ event: e })));
client.on('navdata', (nd) => {
  if (!nd.demo) return;
  out({ navdata: {
    seq: nd.sequenceNumber,
    state: nd.demo.controlState,
    flying: nd.droneState.flying,
    emergency: nd.droneState.emergencyLanding,
    altitude: nd.demo.altitudeMeters,
    vx: nd.demo.xVelocity,
    battery: nd.demo.batteryPercentage,
  } });
});

client.resume();
// Wait on the ground first, so that navdata shows LANDED before TRANS_TAKEOFF.
setTimeout(() => client.takeoff(() => {
  out({ event: 'takeoff-callback' });
  client.front(0.3);
  setTimeout(() => {
    client.stop();
    setTimeout(() => {
      client.land(() => {
        out({ done: true });
        clearTimeout(timer);
        setTimeout(() => process.exit(0), 100);
      });
    }, 1000);
  }, 2000);
}), 1000);
