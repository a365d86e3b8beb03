// Command-line entry of the harness: JSON lines on stdin, one JSON answer per line on stdout.
// See mesh.mjs for what is emulated and ../README.md for the commands.

import { createInterface } from 'node:readline';
import { handle } from './mesh.mjs';

const rl = createInterface({ input: process.stdin, terminal: false });
for await (const line of rl) {
  if (!line.trim()) continue;
  let reply;
  let cmd = {};
  try {
    cmd = JSON.parse(line);
    reply = handle(cmd);
  } catch (e) {
    reply = { ok: false, error: String(e && e.message ? e.message : e) };
  }
  process.stdout.write(JSON.stringify(reply) + '\n');
  if (cmd.op === 'quit') break;
}
rl.close();
