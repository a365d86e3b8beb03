// Firmware in the loop: several emulated RP2040s (rp2040js) running the meshtwin board binary
// (built with `--features emulator`), wired UART to UART, with the relay's USB CDC link (port 4)
// exposed to the caller. Driven by JSON lines on stdin, one JSON line answered on stdout per
// command; diagnostics go to stderr. The protocol is documented in ../README.md.
//
// What is modelled:
// - Time: every chip runs at 125 MHz of emulated time; the chips advance in lockstep slices of
//   at most one UART byte time, so a byte sent at emulated time t reaches the far chip at
//   t + 10 bits / baud exactly (the slice never lets a receiver run past an arrival).
// - UART: the sender's TX FIFO (32 bytes) drains onto the wire at the baud rate and reports
//   full/empty/busy in UARTFR as the PL011 does (rp2040js itself sends instantly); the receiver's
//   32-byte RX FIFO overruns when the firmware does not read in time (counted, byte lost).
//   UARTRSR reads 0 (rp2040js answers 0xffffffff, which would report an overrun on every read).
// - ADC: probe A = ADC0, probe B = ADC1; the count depends on the band the analog switch selects
//   (S0/S1 = GPIO8/9 outputs) and on the pad pull of GPIO26/27, from a table the caller sets.
// - Kind strap GPIO22: driven low for actuated modules, high for sensing ones.
// - Motors: the PWM compare level, TOP and direction pins of each band are reported by `status`.
// - Flash: the image is loaded at 0x10000000, the module ID at 0x101FE000; the calibration page
//   at 0x101FF000 is read back by `status` and survives `restart`.
// - PIO: rp2040js 1.4 steps PIO state machines on host timers, ignoring clock dividers and
//   delay cycles, so the PIO UARTs (ports 2 and 3) cannot keep bit timing: they are not
//   stepped and not wired.

import { readFileSync } from 'node:fs';
import { RP2040, USBCDC, ConsoleLogger, LogLevel } from 'rp2040js';

const FLASH_BASE = 0x10000000;
const ID_OFFSET = 0x1fe000;
const CALIB_OFFSET = 0x1ff000;
const PAGE = 256;
const CYCLE_NS = 8; // 125 MHz
const UART_FIFO = 32;
const UARTFR = 0x18;
const UARTRSR = 0x04;
const FR_TXFE = 1 << 7;
const FR_RXFF = 1 << 6;
const FR_TXFF = 1 << 5;
const FR_RXFE = 1 << 4;
const FR_BUSY = 1 << 3;
const STRAP_PIN = 22;
const SELECT_PINS = [8, 9];
const ADC_PINS = [26, 27];
const DIR_PINS = [18, 19, 20, 21];
// Band -> [PWM slice, channel B?] for GPIO14..17.
const MOTOR_PWM = [
  [7, false],
  [7, true],
  [0, false],
  [0, true],
];
// Port -> UART index (ports 0 and 1 only; 2 and 3 are PIO, 4 is USB).
const UART_OF_PORT = { 0: 0, 1: 1 };

/** Loads the PT_LOAD segments of a 32-bit little-endian ELF that fall in flash. */
export function loadElf(buf) {
  const dv = new DataView(buf.buffer, buf.byteOffset, buf.byteLength);
  if (dv.getUint32(0, false) !== 0x7f454c46 || buf[4] !== 1 || buf[5] !== 1) {
    throw new Error('not a 32-bit little-endian ELF file');
  }
  const phoff = dv.getUint32(0x1c, true);
  const phentsize = dv.getUint16(0x2a, true);
  const phnum = dv.getUint16(0x2c, true);
  const segments = [];
  for (let i = 0; i < phnum; i++) {
    const o = phoff + i * phentsize;
    const type = dv.getUint32(o, true);
    const offset = dv.getUint32(o + 4, true);
    const paddr = dv.getUint32(o + 12, true);
    const filesz = dv.getUint32(o + 16, true);
    if (type !== 1 || filesz === 0) continue;
    if (paddr < FLASH_BASE || paddr + filesz > FLASH_BASE + 0x1000000) continue;
    segments.push({ offset: paddr - FLASH_BASE, bytes: buf.subarray(offset, offset + filesz) });
  }
  if (segments.length === 0) throw new Error('ELF file has no segment in flash');
  return segments;
}

/** The link from one chip's UART TX to another chip's UART RX. */
class Wire {
  constructor(from, fromUart, to, toUart) {
    this.from = from;
    this.to = to;
    this.toUart = toUart;
    this.txFifo = [];
    this.lineFreeNs = 0;
    this.inFlight = [];
    this.bytes = 0;
    this.overruns = 0;
    this.late = 0;
    // Byte trace (`trace`): [start ns, from module, from UART, to module, byte] per byte put
    // on the line, or null when off.
    this.trace = null;
    this.sendAlarm = from.rp2040.clock.createAlarm(() => this.startNext());
    this.recvAlarm = to.rp2040.clock.createAlarm(() => this.arrive());
    this.fromUart = fromUart;
  }
  byteNs() {
    // Before the firmware sets the divider rp2040js reports an infinite rate: assume 1 Mbaud.
    let baud = this.from.rp2040.uart[this.fromUart].baudRate;
    if (!Number.isFinite(baud) || baud <= 0) baud = 1000000;
    return Math.max(1000, Math.round(1e10 / baud));
  }
  /** The firmware wrote a byte to the sender's data register. */
  write(b) {
    this.txFifo.push(b);
    if (!this.sendAlarm.scheduled) this.startNext();
  }
  busy() {
    return this.sendAlarm.scheduled;
  }
  /** The shift register takes the next byte from the TX FIFO. */
  startNext() {
    // rp2040js leaves `scheduled` set on an alarm that fired.
    this.sendAlarm.scheduled = false;
    if (this.txFifo.length === 0) return;
    const b = this.txFifo.shift();
    const now = this.from.rp2040.clock.nanos;
    const t = now + this.byteNs();
    if (this.trace) this.trace.push([now, this.from.index, this.fromUart, this.to.index, b]);
    this.inFlight.push({ t, b });
    this.sendAlarm.schedule(t - now);
  }
  /** Before the receiver runs a slice: arm the arrival of the next byte. */
  arm() {
    if (this.recvAlarm.scheduled || this.inFlight.length === 0) return;
    const now = this.to.rp2040.clock.nanos;
    const d = this.inFlight[0].t - now;
    if (d < 0) this.late++;
    this.recvAlarm.schedule(Math.max(0, d));
  }
  arrive() {
    this.recvAlarm.scheduled = false;
    const now = this.to.rp2040.clock.nanos;
    const uart = this.to.rp2040.uart[this.toUart];
    while (this.inFlight.length && this.inFlight[0].t <= now) {
      const { b } = this.inFlight.shift();
      this.bytes++;
      if (uart.rxFIFO.full) this.overruns++;
      else uart.feedByte(b);
    }
    this.arm();
  }
}

/** One emulated T-Module. */
export class Chip {
  constructor(index, segments, spec) {
    this.index = index;
    this.segments = segments;
    this.id = BigInt(spec.id);
    this.actuated = !!spec.actuated;
    this.relay = !!spec.relay;
    this.calibSector = null;
    // adc[band][probe][pull]: probe 0 = A, 1 = B; pull 0 = down, 1 = up. Default: detached.
    this.adc = Array.from({ length: 4 }, () => [
      [0, 4095],
      [0, 4095],
    ]);
    this.adcReads = 0;
    this.hostRx = [];
    this.hostTx = [];
    // PC sampling (`profile`): every n-th instruction, 0 = off.
    this.profileEvery = 0;
    this.profile = new Map();
    // Timeline (`timeline`): time (ns) and PC of every instruction while on, else null.
    this.timeline = null;
    this.usbConnected = false;
    this.boot();
  }

  boot() {
    const rp = new RP2040();
    this.rp2040 = rp;
    rp.logger = new ConsoleLogger(LogLevel.Error);
    for (const s of this.segments) rp.flash.set(s.bytes, s.offset);
    const idBytes = new Uint8Array(8);
    new DataView(idBytes.buffer).setBigUint64(0, this.id, true);
    rp.flash.set(idBytes, ID_OFFSET);
    if (this.calibSector) rp.flash.set(this.calibSector, CALIB_OFFSET);
    // No bootrom: start boot2 directly.
    rp.core.SP = 0x20042000;
    rp.core.PC = FLASH_BASE;
    for (const pio of rp.pio) pio.run = () => {};
    rp.gpio[STRAP_PIN].setInputValue(!this.actuated);
    rp.adc.onADCRead = (ch) => {
      rp.adc.currentChannel = ch;
      rp.adc.channelValues[ch] = this.adcValue(ch);
      this.adcReads++;
      rp.adc.sampleAlarm.schedule(rp.adc.sampleTime * 1000);
    };
    this.wires = [null, null];
    for (let u = 0; u < 2; u++) {
      const uart = rp.uart[u];
      const read = uart.readUint32.bind(uart);
      const write = uart.writeUint32.bind(uart);
      uart.readUint32 = (off) => {
        if (off === UARTRSR) return 0;
        if (off === UARTFR) {
          const w = this.wires[u];
          const q = w ? w.txFifo.length : 0;
          return (
            (uart.rxFIFO.full ? FR_RXFF : 0) |
            (uart.rxFIFO.empty ? FR_RXFE : 0) |
            (q === 0 ? FR_TXFE : 0) |
            (q >= UART_FIFO ? FR_TXFF : 0) |
            (w && w.busy() ? FR_BUSY : 0)
          );
        }
        return read(off);
      };
      uart.writeUint32 = (off, v) => {
        if (off === UARTRSR) return;
        write(off, v);
      };
      uart.onByte = (b) => {
        const w = this.wires[u];
        if (w) w.write(b);
      };
    }
    this.usbConnected = false;
    if (this.relay) {
      const cdc = new USBCDC(rp.usbCtrl);
      this.cdc = cdc;
      // usb-device arms its bulk OUT endpoint at bus reset, before rp2040js's CDC host has
      // read the descriptors (TinyUSB arms it after SET_CONFIGURATION), so the host would drop
      // that request and never send: keep it and hand it over once the endpoints are known.
      const early = new Map();
      const cdcRead = rp.usbCtrl.onEndpointRead;
      rp.usbCtrl.onEndpointRead = (ep, size) => {
        if (cdc.outEndpoint < 0) early.set(ep, size);
        else cdcRead(ep, size);
      };
      cdc.onDeviceConnected = () => {
        this.usbConnected = true;
        if (early.has(cdc.outEndpoint) && cdc.pendingReadSize == null) {
          cdc.pendingReadSize = early.get(cdc.outEndpoint);
        }
        early.clear();
      };
      this.cdc.onSerialData = (buf) => {
        for (const b of buf) this.hostRx.push(b);
      };
    }
  }

  /** Moves bytes the caller wrote into rp2040js's CDC host FIFO (512 bytes) as room frees. */
  feedHost() {
    if (!this.cdc || !this.usbConnected || this.hostTx.length === 0) return;
    const fifo = this.cdc.txFIFO;
    let n = 0;
    while (n < this.hostTx.length && !fifo.full) fifo.push(this.hostTx[n++]);
    this.hostTx.splice(0, n);
    // One OUT transfer with all of it: sendSerialByte per byte would complete the device's
    // armed transfer with the first byte alone.
    if (n > 0 && this.cdc.pendingReadSize != null) {
      const size = this.cdc.pendingReadSize;
      this.cdc.pendingReadSize = null;
      this.cdc.completeRead(size);
    }
  }

  adcValue(ch) {
    const g = this.rp2040.gpio;
    const band = (g[SELECT_PINS[0]].outputValue ? 1 : 0) | (g[SELECT_PINS[1]].outputValue ? 2 : 0);
    const pad = g[ADC_PINS[ch]];
    if (ch > 1) return 0;
    const pull = pad.pullupEnabled && !pad.pulldownEnabled ? 1 : 0;
    return this.adc[band][ch][pull];
  }

  /** Runs this chip until its clock reaches `ns`. */
  runUntil(ns) {
    const { core, clock } = this.rp2040;
    const every = this.profileEvery;
    let n = 0;
    while (clock.nanos < ns) {
      if (core.waiting) {
        const next = clock.nanosToNextAlarm;
        const d = next > 0 ? Math.min(next, ns - clock.nanos) : ns - clock.nanos;
        clock.tick(d);
      } else {
        if (every && n % every === 0) {
          const pc = core.PC;
          this.profile.set(pc, (this.profile.get(pc) || 0) + 1);
        }
        if (this.timeline) this.timeline.push(clock.nanos, core.PC);
        const cycles = core.executeInstruction();
        clock.tick(cycles * CYCLE_NS);
        n++;
      }
    }
    return n;
  }

  motors() {
    const rp = this.rp2040;
    return MOTOR_PWM.map(([slice, b], band) => {
      const ch = rp.pwm.channels[slice];
      const level = b ? ch.cc >>> 16 : ch.cc & 0xffff;
      const pin = rp.gpio[14 + band];
      return {
        level,
        top: ch.top,
        enabled: !!(ch.csr & 1),
        pwm_pin: pin.functionSelect === 4,
        dir: rp.gpio[DIR_PINS[band]].outputValue,
      };
    });
  }

  calibPage() {
    return this.rp2040.flash.subarray(CALIB_OFFSET, CALIB_OFFSET + PAGE);
  }
}

const hex = (bytes) => Buffer.from(bytes).toString('hex');
const unhex = (s) => (s ? [...Buffer.from(s, 'hex')] : []);

export class Mesh {
  constructor(cmd) {
    const segments = loadElf(readFileSync(cmd.firmware));
    if (!Array.isArray(cmd.modules) || cmd.modules.length === 0) {
      throw new Error('init needs at least one module');
    }
    this.chips = cmd.modules.map((m, i) => new Chip(i, segments, m));
    this.relay = this.chips.find((c) => c.relay);
    if (!this.relay) throw new Error('init needs one module with "relay": true');
    this.links = cmd.links || [];
    this.nowNs = 0;
    this.instructions = 0;
    this.wallMs = 0;
    this.wire();
  }

  wire() {
    this.wireList = [];
    const used = new Set();
    for (const l of this.links) {
      const [a, pa, b, pb] = l;
      for (const [c, p] of [
        [a, pa],
        [b, pb],
      ]) {
        if (!this.chips[c]) throw new Error(`link ${JSON.stringify(l)}: no module ${c}`);
        if (!(p in UART_OF_PORT)) {
          throw new Error(`link ${JSON.stringify(l)}: port ${p} is not a hardware UART (0 or 1)`);
        }
        if (used.has(`${c}:${p}`)) throw new Error(`link ${JSON.stringify(l)}: port used twice`);
        used.add(`${c}:${p}`);
      }
    }
    for (const c of this.chips) c.wires = [null, null];
    for (const l of this.links) this.connect(l);
  }

  /** Creates both directions of link `[a, pa, b, pb]`. */
  connect([a, pa, b, pb]) {
    const [A, B, ua, ub] = [this.chips[a], this.chips[b], UART_OF_PORT[pa], UART_OF_PORT[pb]];
    const ab = new Wire(A, ua, B, ub);
    const ba = new Wire(B, ub, A, ua);
    A.wires[ua] = ab;
    B.wires[ub] = ba;
    this.wireList.push(ab, ba);
  }

  /** Advances every chip by `us` of emulated time (or until the relay sent host bytes). */
  run(us, untilRx) {
    const t0 = Date.now();
    const end = this.nowNs + Math.round(us * 1000);
    // Shorter than a byte time by more than the longest instruction, so that no receiver has
    // run past a byte's arrival when it is armed.
    const slice = Math.min(...this.wireList.map((w) => w.byteNs()), 10000) - 200;
    while (this.nowNs < end) {
      const next = Math.min(end, this.nowNs + slice);
      this.relay.feedHost();
      for (const w of this.wireList) w.arm();
      for (const c of this.chips) this.instructions += c.runUntil(next);
      this.nowNs = next;
      if (untilRx && this.relay.hostRx.length) break;
    }
    this.wallMs += Date.now() - t0;
  }

  restart(i) {
    const c = this.chips[i];
    if (!c) throw new Error(`no module ${i}`);
    c.calibSector = c.rp2040.flash.slice(CALIB_OFFSET, CALIB_OFFSET + 4096);
    const t = c.rp2040.clock.nanos;
    c.boot();
    // The new chip's clock starts at 0: bring it to mesh time with the core held in reset.
    c.rp2040.clock.tick(t);
    c.rp2040.core.SP = 0x20042000;
    c.rp2040.core.PC = FLASH_BASE;
    // Its cables are plugged in again (bytes on them are lost); other links keep running.
    this.wireList = this.wireList.filter((w) => w.from !== c && w.to !== c);
    for (const l of this.links) {
      if (l[0] === i || l[2] === i) this.connect(l);
    }
  }
}

let mesh = null;

/** Executes one command of the stdin protocol and returns its answer. */
export function handle(cmd) {
  switch (cmd.op) {
    case 'init':
      mesh = new Mesh(cmd);
      return { ok: true, modules: mesh.chips.length };
    case 'quit':
      return { ok: true };
  }
  if (!mesh) throw new Error('send "init" first');
  switch (cmd.op) {
    case 'adc': {
      const c = mesh.chips[cmd.module];
      if (!c) throw new Error(`no module ${cmd.module}`);
      const t = cmd.counts;
      if (!Array.isArray(t) || t.length !== 4 || t.some((b) => !Array.isArray(b) || b.length !== 4)) {
        throw new Error('counts must be 4 bands x [A down, A up, B down, B up]');
      }
      c.adc = t.map((b) => [
        [b[0], b[1]],
        [b[2], b[3]],
      ]);
      return { ok: true };
    }
    case 'run': {
      const r = mesh.relay;
      if (cmd.tx) {
        if (!r.usbConnected) throw new Error('the relay has not enumerated on USB yet');
        r.hostTx.push(...unhex(cmd.tx));
      }
      mesh.run(cmd.us ?? 1000, !!cmd.until_rx);
      const rx = r.hostRx.splice(0);
      return { ok: true, now_us: mesh.nowNs / 1000, rx: hex(rx), usb: r.usbConnected };
    }
    case 'status': {
      const c = mesh.chips[cmd.module];
      if (!c) throw new Error(`no module ${cmd.module}`);
      return {
        ok: true,
        now_us: mesh.nowNs / 1000,
        motors: c.motors(),
        calib_page: hex(c.calibPage()),
        adc_reads: c.adcReads,
        gpio_out: c.rp2040.sio.gpioValue,
        gpio_oe: c.rp2040.sio.gpioOutputEnable,
        pc: c.rp2040.core.PC,
      };
    }
    case 'profile': {
      // Starts (every > 0) or stops (every = 0) PC sampling of one module; returns and clears
      // the samples taken so far as [pc, count] pairs.
      const c = mesh.chips[cmd.module];
      if (!c) throw new Error(`no module ${cmd.module}`);
      const every = cmd.every ?? 0;
      if (!Number.isInteger(every) || every < 0) throw new Error('every must be an integer >= 0');
      const samples = [...c.profile.entries()];
      c.profile = new Map();
      c.profileEvery = every;
      return { ok: true, samples };
    }
    case 'trace': {
      // Starts (on = true) or stops (on = false) recording every byte put on a UART line;
      // returns and clears the bytes recorded so far as [start ns, from module, from UART,
      // to module, byte], in start order. A byte ends (arrives) one byte time after its start.
      const events = mesh.wireList.flatMap((w) => w.trace || []);
      events.sort((a, b) => a[0] - b[0]);
      for (const w of mesh.wireList) w.trace = cmd.on ? [] : null;
      return { ok: true, byte_ns: mesh.wireList.length ? mesh.wireList[0].byteNs() : 0, events };
    }
    case 'timeline': {
      // Starts (on = true) recording the time and PC of every instruction of one module, or
      // stops it (on = false) and returns, as [pc, count] pairs, the instructions executed in
      // the given windows ([[start ns, end ns], ...], each start inclusive, end exclusive).
      const c = mesh.chips[cmd.module];
      if (!c) throw new Error(`no module ${cmd.module}`);
      if (cmd.on) {
        c.timeline = [];
        return { ok: true, samples: [] };
      }
      const windows = cmd.windows || [];
      if (!Array.isArray(windows) || windows.some((w) => !Array.isArray(w) || w.length !== 2)) {
        throw new Error('windows must be [[start ns, end ns], ...]');
      }
      const t = c.timeline || [];
      c.timeline = null;
      const counts = new Map();
      for (let i = 0; i < t.length; i += 2) {
        const ns = t[i];
        if (windows.some(([a, b]) => ns >= a && ns < b)) {
          counts.set(t[i + 1], (counts.get(t[i + 1]) || 0) + 1);
        }
      }
      return { ok: true, samples: [...counts.entries()] };
    }
    case 'restart':
      mesh.restart(cmd.module);
      return { ok: true };
    case 'stats':
      return {
        ok: true,
        now_us: mesh.nowNs / 1000,
        instructions: mesh.instructions,
        wall_ms: mesh.wallMs,
        wire_bytes: mesh.wireList.reduce((s, w) => s + w.bytes, 0),
        overruns: mesh.wireList.reduce((s, w) => s + w.overruns, 0),
        late: mesh.wireList.reduce((s, w) => s + w.late, 0),
      };
    default:
      throw new Error(`unknown op ${JSON.stringify(cmd.op)}`);
  }
}

