// Drives the meshtwin VR page in headless Chromium with an emulated Meta Quest 3 (iwer), for
// vr/tests/webxr.rs. Usage: node webxr.mjs URL SCREENSHOT.png
// Speaks JSON lines: prints {"step": ...} as it goes; after "presenting" it waits for a line
// "published SEQ" on stdin and then for the page to draw that update; after "done", for
// "restarted SEQ" (a new server on the same port) and then for the page to reconnect to it.
import { readFileSync, writeFileSync } from 'node:fs';
import { createInterface } from 'node:readline';
import { createRequire } from 'node:module';
import { chromium } from 'playwright-core';

const [url, shotPath] = process.argv.slice(2);
if (!url || !shotPath) {
  console.error('usage: node webxr.mjs URL SCREENSHOT.png');
  process.exit(2);
}
const executablePath = process.env.MESHTWIN_CHROMIUM || '/usr/bin/chromium';
const require = createRequire(import.meta.url);
const iwer = readFileSync(require.resolve('iwer/build/iwer.min.js'), 'utf8');

const say = (obj) => process.stdout.write(JSON.stringify(obj) + '\n');
const lines = createInterface({ input: process.stdin });
const nextLine = () => new Promise((resolve, reject) => {
  lines.once('line', resolve);
  lines.once('close', () => reject(new Error('stdin closed')));
});

const consoleErrors = [];
let browser;
try {
  browser = await chromium.launch({
    executablePath,
    headless: true,
    args: [
      '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
      '--disable-sync', '--no-first-run', '--disable-quic', '--enable-unsafe-swiftshader',
    ],
  });
  const context = await browser.newContext({ viewport: { width: 960, height: 600 } });
  // The emulated headset, installed before the page's own scripts run.
  await context.addInitScript({
    content: `${iwer}\n;(() => { const d = new IWER.XRDevice(IWER.metaQuest3);
      d.installRuntime({ forceInstall: true }); window.__iwerDevice = d; })();`,
  });
  const page = await context.newPage();
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  page.on('pageerror', (e) => consoleErrors.push(String(e)));
  const status = () => page.evaluate(() => JSON.parse(JSON.stringify(window.meshtwin)));

  await page.goto(url);
  await page.waitForFunction(
    () => window.meshtwin && window.meshtwin.topology && window.meshtwin.drawnSeq !== null,
    null, { timeout: 20000 });
  say({ step: 'loaded', status: await status() });

  await page.waitForFunction(() => window.meshtwin.xr !== 'none', null, { timeout: 10000 });
  await page.click('#enter-vr', { timeout: 10000 });
  await page.waitForFunction(
    () => window.meshtwin.xr === 'presenting' && window.meshtwin.xrFrames > 5 || window.meshtwin.xr.startsWith('failed'),
    null, { timeout: 15000 });
  say({ step: 'presenting', status: await status() });

  const line = await nextLine();
  const seq = Number(line.split(' ')[1]);
  const t0 = Date.now();
  await page.waitForFunction((s) => window.meshtwin.drawnSeq === s, seq, { timeout: 15000, polling: 'raf' });
  const waitedMs = Date.now() - t0;
  const xrFramesBefore = (await status()).xrFrames;
  const settle0 = Date.now();
  await page.waitForTimeout(500);
  const after = await status();
  const settleSeconds = (Date.now() - settle0) / 1000;

  // The canvas alone (the panel and button hidden), as a person's screenshot.
  await page.evaluate(() => {
    document.getElementById('panel').style.display = 'none';
    document.getElementById('enter-vr').style.display = 'none';
  });
  const png = await page.screenshot({ type: 'png' });
  writeFileSync(shotPath, png);
  const pixels = await page.evaluate(async (b64) => {
    const img = await createImageBitmap(await (await fetch(`data:image/png;base64,${b64}`)).blob());
    const c = new OffscreenCanvas(img.width, img.height);
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, img.width, img.height).data;
    let n = 0, sum = 0, sum2 = 0, coloured = 0;
    for (let i = 0; i < d.length; i += 4) {
      const l = 0.2126 * d[i] + 0.7152 * d[i + 1] + 0.0722 * d[i + 2];
      sum += l; sum2 += l * l; n++;
      const mx = Math.max(d[i], d[i + 1], d[i + 2]), mn = Math.min(d[i], d[i + 1], d[i + 2]);
      if (mx - mn > 60) coloured++; // saturated: a member, not the grey floor or background
    }
    const mean = sum / n;
    return { width: img.width, height: img.height, mean, variance: sum2 / n - mean * mean, coloured: coloured / n };
  }, png.toString('base64'));
  say({ step: 'done', waitedMs, xrFramesBefore, settleSeconds, status: after, pixels, consoleErrors });

  // The server goes away and comes back on the same port: the page reconnects by itself.
  const again = Number((await nextLine()).split(' ')[1]);
  const t1 = Date.now();
  await page.waitForFunction(
    (s) => window.meshtwin.connections === 2 && window.meshtwin.drawnSeq === s, again, { timeout: 15000 });
  say({ step: 'reconnected', waitedMs: Date.now() - t1, status: await status(), consoleErrors });
  await browser.close();
  process.exit(0);
} catch (err) {
  say({ step: 'error', error: String(err && err.stack || err), consoleErrors });
  if (browser) await browser.close().catch(() => {});
  process.exit(1);
}
