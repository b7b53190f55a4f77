// The station's pages in Debian's Chromium (playwright-core from tests/web):
//  - time to interactive: from navigation to the page drawn with its data
//    (the bench screen at 1024x600: its Start button enabled and the last
//    run's result; a run's summary; a lot's histogram; a part's control
//    charts; the review queue), over N loads each, median and spread,
//    beside the same document from a file:// URL (no API: the browser's own
//    floor for this HTML, script and style). Target: under 1 s;
//  - the live plot in virtual time: a quick sweep (69 points) started from
//    the page; how many fit figures it drew, and how long after the run's end
//    the last one (with every point) was on screen.
//   node bench/bench_page.mjs [build/daemon/tiltbenchd] [loads]
// Not a test: numbers for the notes (this machine is shared and noisy).
import { spawn } from 'node:child_process';
import { mkdtempSync, readFileSync, writeFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { createRequire } from 'node:module';

const here = dirname(fileURLToPath(import.meta.url));
const root = join(here, '..');
const require = createRequire(join(root, 'tests', 'web', 'package.json'));
const { chromium } = require('playwright-core');
const daemon = process.argv[2] || join(root, 'build', 'daemon', 'tiltbenchd');
const loads = Number(process.argv[3] || 20);

const dir = mkdtempSync(join(tmpdir(), 'tiltbench-bench-page-'));
const child = spawn(daemon, ['--virtual-time', '--database', join(dir, 't.db'), '--token-file', join(dir, 'token'), '--port', '0'],
  { stdio: ['ignore', 'pipe', 'inherit'] });
const url = await new Promise((resolve, reject) => {
  let out = '';
  child.on('exit', (c) => reject(new Error(`tiltbenchd exited ${c}`)));
  child.stdout.on('data', (d) => {
    out += d;
    const m = out.match(/listening on [^\n]*:(\d+)\n/);
    if (m) resolve(`http://127.0.0.1:${m[1]}`);
  });
});
const token = readFileSync(join(dir, 'token'), 'utf8').trim();
const median = (v) => { const s = [...v].sort((a, b) => a - b); return s[Math.floor(s.length / 2)]; };
const spread = (v) => `median ${median(v).toFixed(0)} ms, min ${Math.min(...v).toFixed(0)}, max ${Math.max(...v).toFixed(0)} (n = ${v.length})`;

const browser = await chromium.launch({
  executablePath: '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
try {
  // Some history first: 10 runs of 3 devices, so the lists have rows.
  for (let i = 0; i < 10; ++i) {
    const r = await fetch(`${url}/api/v1/sweeps`, {
      method: 'POST', headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' },
      body: JSON.stringify({ devices: [`B${i}A`, `B${i}B`, `B${i}C`], lot: `L-${i % 3}`, part_number: 'MA-100', profile: 'quick' }),
    });
    const { id } = await r.json();
    for (;;) {
      const s = await (await fetch(`${url}/api/v1/sweeps/${id}`)).json();
      if (s.state === 'completed') break;
      await new Promise((x) => setTimeout(x, 50));
    }
  }
  const context = await browser.newContext({ viewport: { width: 1024, height: 600 } });
  const page = await context.newPage();
  const file = [];
  const html = await (await fetch(`${url}/`)).text();
  writeFileSync(join(dir, 'index.html'), html.replace('/assets/style.css', `${url}/assets/style.css`).replace(/\/assets\/\w+\.js/g, 'nothing.js'));
  // Each page, and what shows it is drawn with its data.
  const pages = [
    ['bench screen', '/', async () => {
      await page.locator('button:has-text("Start sweep"):enabled').waitFor();
      await page.locator('.bench-result .verdict').first().waitFor();
    }],
    ['run page', '/runs/10', () => page.locator('section[aria-labelledby="h-summary"] tbody tr').first().waitFor()],
    ['lot page', '/lots/L-1', () => page.locator('figure[data-state="drawn"]').first().waitFor()],
    ['part page', '/parts/MA-100', () => page.locator('figure[data-state="drawn"] img[alt^="moving range"]').waitFor()],
    ['review queue', '/review', () => page.locator('section[aria-labelledby="h-awaiting-signature"] tbody tr').first().waitFor()],
  ];
  const times = Object.fromEntries(pages.map(([name]) => [name, []]));
  for (let i = 0; i < loads; ++i) {
    for (const [name, path, drawn] of pages) {
      const t0 = Date.now();
      await page.goto(url + path);
      await drawn();
      times[name].push(Date.now() - t0);
    }
    const t1 = Date.now();
    await page.goto(`file://${join(dir, 'index.html')}`);
    await page.locator('header.top').waitFor();
    file.push(Date.now() - t1);
  }
  for (const [name, v] of Object.entries(times))
    console.log(`${name}, navigation to drawn with its data: ${spread(v)}; ${(median(v) / median(file)).toFixed(1)} x the file:// floor`);
  console.log(`the same document from file:// (no script, no API): ${spread(file)}`);

  // The live plot in virtual time.
  await page.goto(url);
  await page.evaluate((t) => sessionStorage.setItem('tiltbench.token', t), token);
  await page.reload();
  const figures = [];
  page.on('response', (r) => {
    if (!/\/plots\/fit\.svg/.test(r.url()) || r.status() !== 200) return;
    r.text().then((text) => figures.push({ at: Date.now(), points: (text.match(/<circle/g) || []).length - 1 }), () => {});
  });
  await page.fill('#dev-A', 'LIVE1');
  await page.fill('#start-lot', 'L-LIVE');
  await page.selectOption('#start-profile', 'quick');
  const started = Date.now();
  await page.getByRole('button', { name: 'Start sweep' }).click();
  await page.locator('.bench-result .verdict .word').filter({ hasText: /PASS|FAIL|NO VERDICT/ }).first().waitFor({ timeout: 60000 });
  const ended = Date.now();
  await page.waitForTimeout(2500);
  const last = figures[figures.length - 1];
  console.log(`live plot: a quick run took ${ended - started} ms from the click to its verdict on screen; ` +
    `${figures.length} fit figures drawn (at most one a second); the last has ${last ? last.points : 0} points, ` +
    `${last ? last.at - ended : NaN} ms after the verdict appeared`);
} finally {
  await browser.close();
  child.kill('SIGKILL');
  rmSync(dir, { recursive: true, force: true });
}
