// What the browser tests share: a real tiltbenchd of its own per test, Debian's
// Chromium through playwright-core, axe-core, and the REST calls a test makes
// beside the page.
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, readFileSync, writeFileSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { createRequire } from 'node:module';
import { chromium } from 'playwright-core';

export const here = dirname(fileURLToPath(import.meta.url));
export const root = join(here, '..', '..');
export const daemonExe = process.env.TILTBENCHD || join(root, 'build', 'daemon', 'tiltbenchd');
export const shots = process.env.TILTBENCH_SCREENSHOTS || join(root, 'build', 'screenshots');
const chromiumExe = process.env.CHROMIUM || '/usr/bin/chromium';
const axeSource = readFileSync(createRequire(import.meta.url).resolve('axe-core/axe.min.js'), 'utf8');
mkdirSync(shots, { recursive: true });

// A tiltbenchd of its own in a temp dir; resolves when it says where it listens.
export function startDaemon(extra = [], config = null) {
  const dir = mkdtempSync(join(tmpdir(), 'tiltbench-web-'));
  // The simulators' noise pinned (--seed 0: the drivers' own seeds), one known realization, unless a seed is given.
  const args = ['--database', join(dir, 't.db'), '--token-file', join(dir, 'token'), '--port', '0', ...extra,
    ...(extra.includes('--seed') ? [] : ['--seed', '0'])];
  if (config) {
    writeFileSync(join(dir, 'station.json'), JSON.stringify(config));
    args.push('--config', join(dir, 'station.json'), '--presets-dir', join(root, 'config', 'devices'));
  }
  const child = spawn(daemonExe, args, { stdio: ['ignore', 'pipe', 'pipe'] });
  let err = '';
  child.stderr.on('data', (d) => { err += d; });
  return new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`tiltbenchd did not start: ${err}`)), 15000);
    child.on('exit', (code) => reject(new Error(`tiltbenchd exited ${code}: ${err}`)));
    child.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/listening on [^\n]*:(\d+)\n/);
      if (m) {
        clearTimeout(timer);
        const token = readFileSync(join(dir, 'token'), 'utf8').trim();
        resolve({ url: `http://127.0.0.1:${m[1]}`, token, dir, pid: child.pid, stop: () => { child.kill('SIGKILL'); rmSync(dir, { recursive: true, force: true }); } });
      }
    });
  });
}

export function launchBrowser() {
  return chromium.launch({
    executablePath: chromiumExe,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--font-render-hinting=none'],
  });
}

// A page that fails the test on any script error or CSP violation.
export async function openPage(browser, url, viewport = { width: 1280, height: 900 }, options = {}) {
  const context = await browser.newContext({ viewport, ...options });
  const page = await context.newPage();
  const problems = [];
  page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
  // The answers a working page gets that are not 2xx: the 401 that asks for the
  // token, no prompt waiting (404), a figure of a run with too few points yet (409).
  const expected = [/^401 /, /^404 GET \/api\/v1\/prompts\/current$/, /^409 GET \/api\/v1\/sweeps\/\d+\/plots\/fit\.svg$/,
    /^409 GET \/api\/v1\/sweeps\/\d+\/fit\.json$/];
  page.on('response', (r) => {
    const what = `${r.status()} ${r.request().method()} ${new URL(r.url()).pathname}`;
    if (r.status() >= 400 && !expected.some((e) => e.test(what))) {
      problems.push(`HTTP ${what}`);
      // Why, on the test's output (the full address and the answer): a failure explains itself.
      r.text().then((t) => console.error(`unexpected HTTP ${r.status()} ${r.url()}: ${t.slice(0, 400)}`), () => {});
    }
  });
  page.on('console', (m) => {  // a failed load is reported above, with its address
    if (m.type() === 'error' && !/^Failed to load resource/.test(m.text())) problems.push(`console: ${m.text()}`);
  });
  await page.goto(url);
  return { context, page, problems };
}

export async function axeViolations(page) {
  await page.evaluate(axeSource);  // through the DevTools protocol: the page's CSP rightly forbids injected script
  const r = await page.evaluate(() => window.axe.run(document, { runOnly: ['wcag2a', 'wcag2aa'] }));
  return r.violations.map((v) => `${v.id}: ${v.help} (${v.nodes.map((n) => n.target.join(' ')).join('; ')})`);
}

export async function api(d, method, path, body) {
  const res = await fetch(d.url + path, {
    method, headers: { Authorization: `Bearer ${d.token}`, 'Content-Type': 'application/json' }, body: body ? JSON.stringify(body) : undefined,
  });
  assert.ok(res.ok, `${method} ${path}: ${res.status} ${await res.clone().text()}`);
  return res.json();
}

// Until the run is in a final state (not merely out of one list of busy ones:
// a run just started is in preflight, one being analysed in analysing).
export async function waitRunEnd(d, run) {
  for (let i = 0; i < 600; ++i) {
    const r = await api(d, 'GET', `/api/v1/sweeps/${run}`);
    if (['completed', 'failed', 'aborted', 'interrupted'].includes(r.state)) return r;
    await new Promise((x) => setTimeout(x, 100));
  }
  throw new Error(`run ${run} did not end`);
}

// An eight-slot bench whose slot G holds a 2.0 deg reject (the others good); the inclinometer 0.15 deg off the plate.
export function eightSlotConfig() {
  const ex = [0.30, -0.20, 0.45, 0.10, -0.35, 0.25, 2.00, 0.05];
  return {
    station: 'web-eight', fixture_name: 'plate',
    drivers: {
      fixture: { type: 'sim', slew_deg_per_s: 30, ringing_deg: 0.05, settle_time_constant_s: 0.2 },
      inclinometer: { type: 'sim', resolution_deg: 0.1, noise_deg: 0.03, sample_period_s: 0.02, zero_offset_deg: 0.15 },
      accelerometer: { type: 'sim', sample_period_s: 0.002, duts: ex.map((e, k) => ({ name: `D${k}`, offset_v: 2.0 + 0.05 * k, sensitivity_v_per_g: 0.1, misalignment_deg: e, noise_v: 0.002 })) },
    },
    duts: ex.map((_, k) => ({ slot: String.fromCharCode(65 + k), channel: k })),
    profiles: [{ name: 'quick', ranges: [{ from_deg: -180, to_deg: 0, step_deg: 5 }], dense: [{ from_deg: -110, to_deg: -70, step_deg: 1 }],
      settle: { window_s: 0.3, max_deviation_deg: 0.1, max_drift_deg_per_s: 0.2, timeout_s: 20 }, samples_per_point: 8 }],
    limits: [{ part_number: 'MA-100', max_abs_misalignment_deg: 1.0 }],
  };
}

