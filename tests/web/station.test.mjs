// The station web page in a real browser: Debian's Chromium driven by
// playwright-core against a real tiltbenchd on loopback, the page checked by
// axe-core. Screenshots go to $TILTBENCH_SCREENSHOTS (default build/screenshots).
//   node --test tests/web/station.test.mjs   (TILTBENCHD=path/to/tiltbenchd)
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, existsSync } from 'node:fs';
import { join } from 'node:path';
import { root, daemonExe, shots, startDaemon, launchBrowser, openPage as open, axeViolations, api, waitRunEnd, eightSlotConfig } from './helpers.mjs';

let browser;
before(async () => {
  assert.ok(existsSync(daemonExe), `no tiltbenchd at ${daemonExe} (set TILTBENCHD)`);
  browser = await launchBrowser();
});
after(async () => { await browser?.close(); });
const openPage = (url, viewport) => open(browser, url, viewport);

test('the page is served with a CSP and no inline script, its assets compiled in', async () => {
  const d = await startDaemon(['--virtual-time']);
  try {
    const res = await fetch(d.url + '/');
    assert.equal(res.status, 200);
    const csp = res.headers.get('content-security-policy');
    assert.match(csp, /script-src 'self'/);
    assert.doesNotMatch(csp, /unsafe-inline|unsafe-eval/);
    const html = await res.text();
    assert.doesNotMatch(html, /<script>(?!<)/, 'an inline script');
    assert.doesNotMatch(html, /https?:\/\/(?!127\.)/, 'an outside address (a CDN)');
    for (const p of ['/runs/1', '/devices/A001', '/lots/L-A', '/parts/MA-100']) assert.equal((await fetch(d.url + p)).status, 200, p);
    assert.equal((await fetch(d.url + '/assets/app.js')).headers.get('content-type'), 'text/javascript; charset=utf-8');
    assert.equal((await fetch(d.url + '/assets/nothing.js')).status, 404);
    assert.equal((await fetch(d.url + '/nowhere')).status, 404);
  } finally { d.stop(); }
});

test('an operator starts a sweep from the form: the token is asked once, the run ends with PASS per device', async () => {
  const d = await startDaemon(['--virtual-time']);
  const { context, page, problems } = await openPage(d.url);
  try {
    await page.getByRole('heading', { name: 'Start', exact: true }).waitFor();
    assert.equal(await page.locator('#engine-state').textContent(), 'idle');
    await page.fill('#dev-A', 'A001');
    await page.fill('#dev-B', 'A002');
    await page.fill('#dev-C', 'A003');
    await page.fill('#start-lot', 'L-WEB');
    await page.selectOption('#start-profile', 'quick');
    await page.locator('details.start-more summary').click();
    await page.fill('#start-operator', 'ann');
    await page.getByRole('button', { name: 'Start sweep' }).click();
    // 401 without a token: the page asks someone to sign in (here with the token file's token), keeps the
    // token in sessionStorage and sends the request again.
    await page.locator('#token-dialog').waitFor({ state: 'visible' });
    await page.screenshot({ path: join(shots, 'token-dialog.png') });
    await page.locator('#token-details summary').click();
    await page.fill('#token-input', d.token);
    await page.locator('#token-form button[type=submit]').click();
    await page.getByText(/Run 1 started/).waitFor();
    assert.equal(await page.evaluate(() => sessionStorage.getItem('tiltbench.token')), d.token);
    assert.deepEqual(await context.cookies(), [], 'the page sets no cookie');
    const run = await waitRunEnd(d, 1);
    assert.equal(run.state, 'completed');
    // The result: a big PASS (or FAIL) per device, as the verdicts say.
    await page.locator('.verdict .word').first().waitFor({ timeout: 15000 });
    const words = await page.locator('.verdict .word').allTextContents();
    const word = { pass: 'PASS', fail: 'FAIL', no_verdict: 'NO VERDICT', pending: 'PENDING', review: 'REVIEW' };
    assert.deepEqual(words, run.sweeps.map((s) => word[run.determinations.find((d) => d.serial === s.device).state]));
    assert.deepEqual(await page.locator('.verdict .serial').allTextContents(), ['A001 · slot A', 'A002 · slot B', 'A003 · slot C']);
    assert.equal(run.operator, 'ann');
    await page.screenshot({ path: join(shots, 'station.png'), fullPage: true });
    // It stays after a reload until the next start.
    await page.reload();
    await page.locator('.verdict .word').first().waitFor();
    assert.deepEqual(await page.locator('.verdict .word').allTextContents(), words);
    assert.deepEqual(await axeViolations(page), []);
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('an operator signs in with name and password: the header names them, their run records them, signing out ends the session', async () => {
  const d = await startDaemon(['--virtual-time']);
  const { context, page, problems } = await openPage(d.url);
  try {
    await api(d, 'POST', '/api/v1/users', { name: 'olga', role: 'operator', password: 'olga-password' });
    await page.getByRole('heading', { name: 'Start', exact: true }).waitFor();
    await page.locator('#token-button').click();
    await page.locator('#token-dialog').waitFor({ state: 'visible' });
    await page.fill('#signin-name', 'olga');
    await page.check('input[name="signin-kind"][value="password"]');  // the bench screen offers the PIN first
    await page.fill('#signin-secret', 'not her password');
    await page.locator('#token-form button[type=submit]').click();
    await page.locator('#signin-error').waitFor({ state: 'visible' });
    assert.match(await page.locator('#signin-error').textContent(), /the name or the password is wrong/);
    assert.equal(await page.locator('#signin-secret').inputValue(), '', 'a refused password is not kept in the field');
    await page.fill('#signin-secret', 'olga-password');
    await page.screenshot({ path: join(shots, 'sign-in.png') });
    await page.locator('#token-form button[type=submit]').click();
    await page.locator('#token-dialog').waitFor({ state: 'hidden' });
    assert.equal(await page.locator('#token-button').textContent(), 'olga · operator');
    const token = await page.evaluate(() => sessionStorage.getItem('tiltbench.token'));
    assert.match(token, /^tbu_[0-9a-f]{64}$/);
    await page.fill('#dev-A', 'C001');
    await page.fill('#start-lot', 'L-SIGNED');
    await page.selectOption('#start-profile', 'quick');
    await page.getByRole('button', { name: 'Start sweep' }).click();
    await page.getByText(/Run 1 started/).waitFor();
    const run = await waitRunEnd(d, 1);
    assert.equal(run.started_by, 'olga');
    assert.equal(run.operator, 'olga');
    await page.screenshot({ path: join(shots, 'signed-in.png') });
    const audit = await api(d, 'GET', '/api/v1/audit');
    assert.ok(audit.entries.some((e) => e.action === 'POST /api/v1/sweeps' && e.user === 'olga' && e.status === 202));
    assert.ok(audit.entries.some((e) => e.action === 'POST /api/v1/sessions' && e.user === 'olga' && e.status === 401));
    // Signing out revokes the session at the station, not only in the tab.
    await page.locator('#token-button').click();
    await page.locator('#token-forget').click();
    await page.locator('#token-dialog').waitFor({ state: 'hidden' });  // closed once the station has revoked it
    assert.equal(await page.locator('#token-button').textContent(), 'Sign in');
    assert.equal(await page.evaluate(() => sessionStorage.getItem('tiltbench.token')), null);
    const after = await fetch(d.url + '/api/v1/sessions/current', { headers: { Authorization: `Bearer ${token}` } });
    assert.equal(after.status, 401);
    assert.deepEqual(await axeViolations(page), []);
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('run, device, lot and part pages show their tables, figures and downloads', async () => {
  const d = await startDaemon(['--virtual-time']);
  const { context, page, problems } = await openPage(d.url);
  try {
    for (const [lot, serials] of [['L-1', ['B001', 'B002', 'B003']], ['L-2', ['B004', 'B005', 'B006']]]) {
      const r = await api(d, 'POST', '/api/v1/sweeps', { devices: serials, lot, part_number: 'MA-100', profile: 'quick', operator: 'bo' });
      await waitRunEnd(d, r.id);
    }
    await page.evaluate((t) => sessionStorage.setItem('tiltbench.token', t), d.token);
    // Every figure the pages fetch, by path, to count its points.
    const svgs = new Map();
    // (A body still arriving when the test closes its context is not wanted: its rejection is dropped, not left unhandled.)
    page.on('response', (r) => {
      if (!r.ok() || !/\/plots\//.test(r.url())) return;
      r.text().then((t) => svgs.set(new URL(r.url()).pathname + new URL(r.url()).search, t), () => {});
    });
    const pages = [
      ['/runs/1', 'Run 1', 'run.png'], ['/devices/B002', 'Device B002', 'device.png'],
      ['/lots/L-1', 'Lot L-1', 'lot.png'], ['/parts/MA-100', 'Part MA-100', 'part.png'],
    ];
    for (const [path, heading, shot] of pages) {
      await page.goto(d.url + path);
      await page.getByRole('heading', { level: 1, name: heading }).waitFor();
      if (path.startsWith('/runs/')) await page.locator('details.estimates-detail summary').click();  // the summary first, the detail folded
      await page.locator('figure[data-state="drawn"]').first().waitFor();
      await page.screenshot({ path: join(shots, shot), fullPage: true });
      assert.deepEqual(await axeViolations(page), [], path);
    }
    // Each figure has its points: a run's fit one mark a point (and the legend's), a device's history
    // one a sweep, a lot's histogram one bar per filled bin adding up to its devices.
    const run1 = await api(d, 'GET', '/api/v1/sweeps/1');
    const circles = (t) => (t.match(/<circle/g) || []).length;
    assert.equal(circles(svgs.get('/api/v1/sweeps/1/plots/fit.svg?device=B001')), run1.sweeps[0].points + 1);
    assert.equal(circles(svgs.get('/api/v1/devices/B002/plots/history.svg')), 1 + 1, 'one sweep, one legend mark');
    const bars = [...svgs.get('/api/v1/lots/L-1/plots/histogram.svg').matchAll(/<g class="bars"[^>]*>([\s\S]*?)<\/g>/g)][0][1];
    assert.ok((bars.match(/<rect/g) || []).length >= 1 && (bars.match(/<rect/g) || []).length <= 3);
    const trend = [...svgs.keys()].find((k) => k.startsWith('/api/v1/parts/MA-100/plots/trend.svg?judged_by=sine_fit&quantity=E'));
    assert.match(svgs.get(trend), />L-1<\/text>[\s\S]*>L-2<\/text>/);
    // The certificate opens in the browser as it prints: the fit inline with every point.
    await page.goto(d.url + '/api/v1/devices/B001/certificate');
    await page.getByRole('heading', { level: 1, name: 'Calibration certificate' }).waitFor();
    assert.match(await page.locator('meta[name="certificate-number"]').getAttribute('content'), /^[A-Za-z0-9._-]+-C\d{6}$/);
    assert.equal(await page.locator('.figure svg circle').count(), run1.sweeps[0].points + 1);
    assert.equal(await page.locator('.verdict').textContent(), run1.sweeps[0].verdict.pass ? 'PASS' : 'FAIL');
    await page.screenshot({ path: join(shots, 'certificate.png'), fullPage: true });
    assert.deepEqual(await axeViolations(page), [], 'certificate');
    // The run page: every estimator per device, the four figures, the downloads.
    await page.goto(d.url + '/runs/1');
    await page.getByRole('heading', { level: 1, name: 'Run 1' }).waitFor();
    // It opens with the summary: a row a slot, the determination's value, U and word.
    const summary = await page.locator('section[aria-labelledby="h-summary"] tbody tr').allTextContents();
    assert.equal(summary.length, 3);
    assert.match(summary[0], /^AB001single/);
    assert.match(summary[0], /E [+−]\d\.\d{3}°± 0\.\d{3}° \(k 1\.9\d\)(PASS|FAIL)/);
    assert.equal(await page.locator('section:has(h2:text("B001"))').isVisible(), false, 'the per-estimator detail is folded');
    await page.locator('details.estimates-detail summary').click();
    const rows = await page.locator('section:has(h2:text("B001")) tbody tr td:first-child').allTextContents();
    assert.deepEqual(rows, ['sine_fit', 'harmonic_fit', 'analytical_fit', 'differential', 'reciprocal_differential']);
    const section = page.locator('section:has(h2:text("B001"))');
    for (const kind of ['residuals', 'derivative', 'reciprocal']) {
      await section.getByRole('button', { name: kind, exact: true }).click();
      await section.locator(`figure[data-state="drawn"] img[alt^="${kind} of B001"]`).waitFor();
    }
    const [dl] = await Promise.all([page.waitForEvent('download'), page.getByRole('button', { name: 'Points (CSV)' }).click()]);
    const csv = readFileSync(await dl.path(), 'utf8');
    assert.match(csv, /^seq,time_utc,target_deg,angle_deg,angle_deg_std,temperature_c,humidity_pct,B001_v,/, 'the header first');
    assert.equal(csv.trim().split('\n').filter((l) => /^\d/.test(l)).length, 69, 'every point of the quick profile');
    // The lot page names its numbers against the spec.
    await page.goto(d.url + '/lots/L-2');
    await page.getByRole('heading', { level: 1, name: 'Lot L-2' }).waitFor();
    const stats = await api(d, 'GET', '/api/v1/lots/L-2');
    const spec = await page.locator('section:has(h2:text("Against the spec")) dd').allTextContents();
    assert.equal(spec[0], stats.spec.estimator);
    assert.equal(spec[1], `|E| ≤ ${stats.spec.limit_deg}°`);
    assert.equal(spec[3], `${(stats.spec.yield * 100).toFixed(1)} %`);
    // Navigation inside the page keeps it one document.
    await page.getByRole('link', { name: 'B005' }).first().click();
    await page.getByRole('heading', { level: 1, name: 'Device B005' }).waitFor();
    assert.equal(new URL(page.url()).pathname, '/devices/B005');
    await page.goBack();
    await page.getByRole('heading', { level: 1, name: 'Lot L-2' }).waitFor();
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('a manual fixture: the prompt shows target and live angle in large type, Take point takes it, Abort ends the run', async () => {
  const config = JSON.parse(readFileSync(join(root, 'config', 'examples', 'station-prompt-sim.json'), 'utf8'));
  // The simulated operator stops 2 deg off: outside the 0.5 deg tolerance, so only the button takes a point.
  config.drivers.fixture.simulated_operator = { slew_deg_per_s: 200, error_deg: 2.0 };
  delete config.database;
  const d = await startDaemon([], config);
  const { context, page, problems } = await openPage(d.url, { width: 1280, height: 800 });
  try {
    await page.evaluate((t) => sessionStorage.setItem('tiltbench.token', t), d.token);
    await page.reload();
    await page.fill('#dev-A', 'MA6');
    await page.fill('#start-lot', 'L-HAND');
    await page.fill('#start-part', 'MA-100');
    await page.getByRole('button', { name: 'Start sweep' }).click();
    const prompt = page.locator('section.prompt');
    await prompt.waitFor({ state: 'visible' });
    await prompt.locator('.angle.target .value').filter({ hasText: '−110.0°' }).waitFor();
    // The live angle arrives from the inclinometer while the operator tilts; it ends 2 deg off.
    await prompt.locator('.direction.off').filter({ hasText: /tilt 2\.\d° (up|down)/ }).waitFor({ timeout: 15000 });
    const now = Number((await prompt.locator('.angle.now .value').textContent()).replace('−', '-').replace('°', ''));
    assert.ok(Math.abs(now - -110) > 1.5 && Math.abs(now - -110) < 2.5, `live angle ${now}`);
    const size = await prompt.locator('.angle.now .value').evaluate((e) => parseFloat(getComputedStyle(e).fontSize));
    assert.ok(size >= 48, `the live angle in ${size} px type`);
    await page.screenshot({ path: join(shots, 'prompt.png') });
    // A page opened while the prompt waits shows it at once (GET /api/v1/prompts/current), on a 10" screen too.
    await page.setViewportSize({ width: 1024, height: 600 });
    await page.reload();
    await prompt.locator('.angle.target .value').filter({ hasText: '−110.0°' }).waitFor();
    await prompt.locator('.direction.off').filter({ hasText: /tilt 2\.\d° (up|down)/ }).waitFor({ timeout: 15000 });
    for (const name of ['Take point', 'Pause', 'Abort']) {
      const box = await prompt.getByRole('button', { name, exact: true }).boundingBox();
      assert.ok(box && box.y + box.height <= 600 && box.height >= 44, `${name} on screen and big enough to touch: ${JSON.stringify(box)}`);
    }
    await page.screenshot({ path: join(shots, 'prompt-10inch.png') });
    await prompt.getByRole('button', { name: 'Take point' }).click();
    // The next point of the manual profile (-110, then the dense -95, -90, -85 about the extremum).
    await prompt.locator('.angle.target .value').filter({ hasText: '−95.0°' }).waitFor({ timeout: 15000 });
    let run = await api(d, 'GET', '/api/v1/sweeps/1');
    assert.equal(run.sweeps[0].points, 1);
    assert.deepEqual(await axeViolations(page), []);
    await prompt.getByRole('button', { name: 'Abort' }).click();
    await prompt.waitFor({ state: 'hidden' });
    run = await waitRunEnd(d, 1);
    assert.equal(run.state, 'aborted');
    assert.equal(run.sweeps[0].points, 1, 'the point taken is kept');
    await page.locator('.verdict .word').filter({ hasText: 'ABORTED' }).waitFor();
    const audit = await api(d, 'GET', '/api/v1/audit');
    assert.equal(audit.entries.filter((e) => /^POST \/api\/v1\/prompts\/\d+$/.test(e.action)).length, 2, 'both prompt answers are audited');
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('a serial typed only in slot G is swept on slot G: its 2 deg reject shows FAIL, never slot A\'s PASS', async () => {
  const d = await startDaemon(['--virtual-time'], eightSlotConfig());
  const { context, page, problems } = await openPage(d.url);
  try {
    await page.evaluate((t) => sessionStorage.setItem('tiltbench.token', t), d.token);
    await page.reload();
    await page.getByRole('heading', { name: 'Start', exact: true }).waitFor();
    await page.fill('#dev-G', 'SN7');
    await page.fill('#start-lot', 'L-SLOT');
    await page.fill('#start-part', 'MA-100');
    await page.selectOption('#start-profile', 'quick');
    await page.getByRole('button', { name: 'Start sweep' }).click();
    await page.getByText(/Run 1 started/).waitFor();
    const run = await waitRunEnd(d, 1);
    assert.equal(run.state, 'completed');
    assert.equal(run.sweeps.length, 1);
    assert.equal(run.sweeps[0].channel, 'G', 'the serial is swept in the slot it was typed in');
    assert.equal(run.determinations[0].state, 'fail');
    await page.locator('.verdict .word').first().waitFor({ timeout: 15000 });
    assert.deepEqual(await page.locator('.verdict .word').allTextContents(), ['FAIL']);
    assert.match(await page.locator('.verdict .serial').first().textContent(), /SN7 · slot G/);
    await page.screenshot({ path: join(shots, 'slot-g.png'), fullPage: true });
    // The run page says the same, with the determination's plan, value and rule.
    await page.goto(d.url + '/runs/1');
    await page.getByRole('heading', { level: 1, name: 'Run 1' }).waitFor();
    const line = await page.locator('.verdict-line').first().textContent();
    assert.match(line, /^FAIL: single plan · E \+[12]\.\d+° ± 0\.\d+ \(U 0\.\d+\) · \|E\| ≤ 1°, simple/);
    assert.deepEqual(await axeViolations(page), []);
    await page.screenshot({ path: join(shots, 'slot-g-run.png'), fullPage: true });
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('an engineer signs a determination on the device page with their password again: the signature is listed, a wrong password signs nothing', async () => {
  const d = await startDaemon(['--virtual-time']);
  const { context, page, problems } = await openPage(d.url);
  try {
    await api(d, 'POST', '/api/v1/users', { name: 'emil', role: 'engineer', password: 'emil-password', full_name: 'Emil Example' });
    const r = await api(d, 'POST', '/api/v1/sweeps', { devices: ['S001'], lot: 'L-SIGN', part_number: 'MA-100', profile: 'quick', operator: 'bo' });
    await waitRunEnd(d, r.id);
    await page.locator('#token-button').click();
    await page.fill('#signin-name', 'emil');
    await page.check('input[name="signin-kind"][value="password"]');  // the bench screen offers the PIN first
    await page.fill('#signin-secret', 'emil-password');
    await page.locator('#token-form button[type=submit]').click();
    await page.locator('#token-dialog').waitFor({ state: 'hidden' });
    await page.goto(d.url + '/devices/S001');
    await page.getByRole('heading', { name: 'Signatures' }).waitFor();
    await page.getByText('Not signed.').waitFor();
    const id = (await api(d, 'GET', '/api/v1/devices/S001/determinations')).determinations[0].id;
    await page.selectOption(`#sign-meaning-${id}`, 'approved');
    await page.fill(`#sign-comment-${id}`, 'checked against drawing 4711');
    await page.fill(`#sign-password-${id}`, 'not the password');
    await page.getByRole('button', { name: 'Sign', exact: true }).click();
    await page.getByText("that is not emil's password: nothing was signed").waitFor();
    assert.equal(await page.locator('#token-dialog').isVisible(), false, 'a wrong signing password does not sign anyone out');
    assert.deepEqual((await api(d, 'GET', `/api/v1/determinations/${id}`)).signatures, []);
    await page.fill(`#sign-password-${id}`, 'emil-password');
    await page.getByRole('button', { name: 'Sign', exact: true }).click();
    await page.getByRole('cell', { name: 'Emil Example (emil, engineer)' }).waitFor();
    assert.equal(await page.getByRole('cell', { name: 'matches' }).count(), 1);
    await page.screenshot({ path: join(shots, 'signature.png'), fullPage: true });
    const sigs = (await api(d, 'GET', `/api/v1/determinations/${id}`)).signatures;
    assert.equal(sigs.length, 1);
    assert.equal(sigs[0].meaning, 'approved');
    assert.equal(sigs[0].comment, 'checked against drawing 4711');
    assert.equal(sigs[0].valid, true);
    assert.deepEqual(await axeViolations(page), []);
    // The one refusal asked for: the wrong password's 403.
    assert.deepEqual(problems, [`HTTP 403 POST /api/v1/determinations/${id}/signatures`]);
  } finally { await context.close(); d.stop(); }
});

test('an engineer answers a retest in review on the device page: rejecting the measurement needs a note, the answer replaces the form', async () => {
  const d = await startDaemon(['--virtual-time'], eightSlotConfig());
  const { context, page, problems } = await openPage(d.url);
  try {
    // RV1 first in slot A (E 0.30, PASS), then retested in slot G (E 2.00): 1.7 deg away, far beyond 3 combined u.
    for (const [slot, run] of [['A', 1], ['G', 2]]) {
      await api(d, 'POST', '/api/v1/sweeps', { devices: { [slot]: 'RV1' }, lot: 'L-RV', part_number: 'MA-100', profile: 'quick' });
      assert.equal((await waitRunEnd(d, run)).state, 'completed');
    }
    const dets = (await api(d, 'GET', '/api/v1/devices/RV1/determinations')).determinations;
    assert.deepEqual(dets.map((x) => x.state), ['review', 'pass']);
    await page.evaluate((t) => sessionStorage.setItem('tiltbench.token', t), d.token);
    await page.goto(d.url + '/devices/RV1');
    await page.getByRole('heading', { name: 'Waiting for review' }).waitFor();
    assert.match(await page.locator('form.review p').first().textContent(), new RegExp(`^Determination ${dets[0].id} \\(lot L-RV\\): single plan`));
    assert.deepEqual(await axeViolations(page), []);
    await page.screenshot({ path: join(shots, 'review.png'), fullPage: true });
    // A rejection without a note is refused, and says why.
    await page.getByRole('button', { name: 'Reject the measurement' }).click();
    await page.getByText(/note: say why the result is rejected/).waitFor();
    await page.fill(`#review-note-${dets[0].id}`, 'slot G was not seated: remount and measure again');
    await page.getByRole('button', { name: 'Reject the measurement' }).click();
    await page.getByRole('heading', { name: 'Determinations' }).waitFor();
    await page.waitForFunction(() => !document.querySelector('form.review'));
    const after = (await api(d, 'GET', '/api/v1/devices/RV1/determinations')).determinations;
    assert.deepEqual(after.map((x) => x.state), ['no_verdict', 'review', 'pass']);  // rejected: measure it again
    assert.equal(after[0].supersedes, dets[0].id);
    assert.match(after[0].reason, /^rejected on review: slot G was not seated/);
    const rows = await page.locator('section[aria-labelledby="h-determinations"] tbody tr').allTextContents();
    assert.match(rows[0], /NO VERDICT/);
    assert.deepEqual(problems.filter((p) => !/^HTTP 400 POST \/api\/v1\/determinations\/\d+\/review$/.test(p)), []);
  } finally { await context.close(); d.stop(); }
});

test('a two-axis campaign of a magnitude part: the lot page shows its 2 deg E_x device FAIL on the campaign, none of its steps as retests', async () => {
  const config = eightSlotConfig();
  config.limits.push({ part_number: 'MA-MAG', max_abs_misalignment_deg: 1.0, quantity: 'magnitude', plan: 'two_axis' });
  const d = await startDaemon(['--virtual-time'], config);
  const { context, page, problems } = await openPage(d.url);
  try {
    const started = await api(d, 'POST', '/api/v1/campaigns', { devices: { A: 'CM-A', C: 'CM-C', G: 'CM-G' }, lot: 'L-CM', part_number: 'MA-MAG', profile: 'quick', orientations: [0, 90, 180, 270] });
    // Answer each remount prompt until the campaign ends.
    let c;
    for (let i = 0; i < 3000; ++i) {
      c = await api(d, 'GET', `/api/v1/campaigns/${started.id}`);
      if (['completed', 'failed', 'aborted'].includes(c.state)) break;
      const p = await fetch(d.url + '/api/v1/prompts/current', { headers: { Authorization: `Bearer ${d.token}` } });
      if (p.status === 200) {
        const prompt = await p.json();
        if (prompt.kind === 'remount') await api(d, 'POST', `/api/v1/prompts/${prompt.id}`, { action: 'done' });
      }
      await new Promise((x) => setTimeout(x, 20));
    }
    assert.equal(c.state, 'completed');
    await page.goto(d.url + '/lots/L-CM');
    await page.getByRole('heading', { level: 1, name: 'Lot L-CM' }).waitFor();
    await page.locator('section[aria-labelledby="h-devices"] tbody tr').first().waitFor();
    const rows = await page.locator('section[aria-labelledby="h-devices"] tbody tr').allTextContents();
    assert.equal(rows.length, 3);
    const g = rows.find((r) => r.startsWith('CM-G'));
    assert.match(g, /two-axis \(magnitude\)/);
    assert.match(g, /FAIL/);
    assert.doesNotMatch(g, /PASS/);
    for (const r of rows.filter((x) => !x.startsWith('CM-G'))) assert.match(r, /PASS/);
    const spec = await page.locator('section[aria-labelledby="h-against-the-spec"]').textContent();
    assert.match(spec, /limit\|E\| \(magnitude\) ≤ 1°/);
    assert.match(spec, /judged3 \(2 passed\)/);
    assert.match(spec, /failuresCM-G/);
    assert.equal(await page.locator('section[aria-labelledby="h-retests"]').count(), 0, 'a campaign\'s steps are not retests');
    assert.deepEqual(await axeViolations(page), []);
    await page.screenshot({ path: join(shots, 'lot-campaign.png'), fullPage: true });
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});
