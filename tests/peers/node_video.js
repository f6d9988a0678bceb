// Read the emulator's live video with node-ar-drone 0.3.3's own TcpVideoStream and PaVEParser.
// Usage: node node_video.js VIDEO_PORT FRAMES   (the emulator on 127.0.0.1)
// Prints one JSON object per parsed frame ({"frame": {...header fields, payload base64}}), then
// {"done": true}. Exits 1 on a stream error (e.g. its 1 s silence timeout) or an overall timeout.
'use strict';
const path = require('path');
const modules = process.env.AR_DRONE_MODULES || path.join(__dirname, '..', '..', '.peers', 'node', 'node_modules');
const TcpVideoStream = require(path.join(modules, 'ar-drone', 'lib', 'video', 'TcpVideoStream'));
const PaVEParser = require(path.join(modules, 'ar-drone', 'lib', 'video', 'PaVEParser'));

const port = parseInt(process.argv[2], 10);
const wanted = parseInt(process.argv[3], 10);
const out = (obj) => process.stdout.write(JSON.stringify(obj) + '\n');
const timer = setTimeout(() => { out({ error: 'timeout' }); process.exit(1); }, 20000);

const video = new TcpVideoStream({ ip: '127.0.0.1', port: port, timeout: 1000 });
const parser = new PaVEParser();
let seen = 0;
let finished = false;
parser.on('data', (frame) => {
  if (finished) return;
  out({ frame: {
    signature: frame.signature,
    version: frame.version,
    video_codec: frame.video_codec,
    header_size: frame.header_size,
    payload_size: frame.payload_size,
    encoded_width: frame.encoded_stream_width,
    encoded_height: frame.encoded_stream_height,
    display_width: frame.display_width,
    display_height: frame.display_height,
    frame_number: frame.frame_number,
    timestamp: frame.timestamp,
    frame_type: frame.frame_type,
    header1_size: frame.header1_size,
    header2_size: frame.header2_size,
    stream_byte_position_lw: frame.stream_byte_position_lw,
    payload: frame.payload.toString('base64'),
  } });
  seen += 1;
  if (seen >= wanted) {
    finished = true;
    out({ done: true });
    clearTimeout(timer);
    video.end();
    setTimeout(() => process.exit(0), 50);
  }
});
parser.on('error', (err) => { out({ error: 'parser: ' + err.message }); process.exit(1); });
video.on('error', (err) => { if (!finished) { out({ error: 'stream: ' + err.message }); process.exit(1); } });
video.on('data', (buf) => parser.write(buf));
video.connect((err) => { if (err) { out({ error: 'connect: ' + err.message }); process.exit(1); } });
