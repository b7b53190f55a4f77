// The bench screen as an operator uses it: a 1024x600 touch screen, every
// button tapped (touch events), a name and PIN to sign in; a reversal pair
// and a two-axis campaign run start to finish, the remount prompts and the
// per-slot results seen without scrolling; the live view of a run in real
// time. Screenshots go to $TILTBENCH_SCREENSHOTS (default build/screenshots).
//   node --test tests/web/bench.test.mjs   (TILTBENCHD=path/to/tiltbenchd)
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync } from 'node:fs';
import { join } from 'node:path';
import { daemonExe, shots, startDaemon, launchBrowser, openPage, axeViolations, api, waitRunEnd, eightSlotConfig } from './helpers.mjs';

let browser;
before(async () => {
  assert.ok(existsSync(daemonExe), `no tiltbenchd at ${daemonExe} (set TILTBENCHD)`);
  browser = await launchBrowser();
});
after(async () => { await browser?.close(); });

const SCREEN = { width: 1024, height: 600 };
const touch = { hasTouch: true, isMobile: false };

// Whether the element is wholly on the screen as it is now (no scrolling).
async function onScreen(locator, height = SCREEN.height) {
  const box = await locator.boundingBox();
  return !!box && box.y >= 0 && box.y + box.height <= height && box.x >= 0 && box.x + box.width <= SCREEN.width;
}

// An operator with a bench PIN signs in through the dialog by name and PIN, tapping.
async function signInWithPin(page, name, pin) {
  await page.locator('#token-button').tap();
  await page.locator('#token-dialog').waitFor({ state: 'visible' });
  assert.equal(await page.locator('input[name="signin-kind"][value="pin"]').isChecked(), true, 'the bench screen offers the PIN first');
  await page.fill('#signin-name', name);
  await page.fill('#signin-secret', pin);
  assert.equal(await page.locator('#signin-secret').getAttribute('inputmode'), 'numeric');
  await page.locator('#token-form button[type=submit]').tap();
  await page.locator('#token-dialog').waitFor({ state: 'hidden' });
  assert.equal(await page.locator('#token-button').textContent(), `${name} · operator`);
}

// The slots by serial, as a barcode scanner types them: the serial, then Enter moves to the next slot.
async function scan(page, serials) {
  await page.locator(`#dev-${Object.keys(serials)[0]}`).tap();
  for (const [slot, serial] of Object.entries(serials)) {
    await page.locator(`#dev-${slot}`).focus();
    await page.keyboard.type(serial);
    await page.keyboard.press('Enter');
  }
}

// A station with an operator "oda" (PIN 4711) signed in at its bench screen, by touch.
async function operatorAtTheBench() {
  const d = await startDaemon(['--virtual-time'], benchConfig());
  const { context, page, problems } = await openPage(browser, d.url, SCREEN, touch);
  await api(d, 'POST', '/api/v1/users', { name: 'oda', role: 'operator', password: 'oda-password-1', pin: '4711' });
  await page.getByRole('heading', { name: 'Start', exact: true }).waitFor();
  await signInWithPin(page, 'oda', '4711');
  return { d, context, page, problems };
}

function benchConfig() {
  const config = eightSlotConfig();
  config.limits.push({ part_number: 'MA-REV', max_abs_misalignment_deg: 1.0, plan: 'reversal' });
  config.limits.push({ part_number: 'MA-MAG', max_abs_misalignment_deg: 1.0, quantity: 'magnitude', plan: 'two_axis' });
  return config;
}

test('an operator runs a reversal pair by touch at 1024x600: the page prompts the remount, starts the partner, shows a word per slot on screen', async () => {
  const { d, context, page, problems } = await operatorAtTheBench();
  try {
    // Start is on screen before anything is typed, and stays there.
    assert.ok(await onScreen(page.getByRole('button', { name: 'Start sweep' })), 'Start on screen');
    await page.getByRole('button', { name: /^Reversal pair/ }).tap();
    await scan(page, { A: 'RP-A', C: 'RP-C', G: 'RP-G' });
    assert.equal(await page.evaluate(() => document.activeElement.id), 'dev-H', 'the scanner\'s Enter moves to the next slot');
    await page.keyboard.press('Enter');  // an empty slot's Enter: on to the last, then the lot
    assert.equal(await page.evaluate(() => document.activeElement.id), 'start-lot', 'Enter after the last slot moves to the lot');
    await page.keyboard.type('L-PAIR');
    await page.fill('#start-part', 'MA-REV');
    await page.selectOption('#start-profile', 'quick');
    const start = page.getByRole('button', { name: 'Start reversal pair' });
    assert.ok(await onScreen(start), 'Start on screen with the form filled');
    await page.screenshot({ path: join(shots, 'bench-start.png') });
    await start.tap();
    await page.getByText('Run 1 started: the 0° half of the pair.').waitFor();
    assert.equal((await waitRunEnd(d, 1)).state, 'completed');
    // The first half's devices wait for their partner; the page says what to do, on screen.
    const partner = page.getByRole('button', { name: 'Remounted at 180°: start the partner' });
    await partner.waitFor({ timeout: 15000 });
    assert.ok(await onScreen(partner), 'the partner button on screen');
    assert.match(await page.locator('.partner-due .prompt-text').textContent(), /Run 1 measured RP-A, RP-C, RP-G at 0°\. Turn each device half a turn/);
    assert.deepEqual(await page.locator('.verdict .word').allTextContents(), ['PENDING', 'PENDING', 'PENDING']);
    await page.screenshot({ path: join(shots, 'bench-remount.png') });
    // A reload shows the same, and so does a config reload (SIGHUP: the engine and API start again on the
    // config): the station's state and its last run, not the tab's and never "no run yet".
    await page.reload();
    await partner.waitFor();
    process.kill(d.pid, 'SIGHUP');
    for (let i = 0; i < 200; ++i) {
      const audit = await api(d, 'GET', '/api/v1/audit').catch(() => null);
      if (audit && audit.entries.some((e) => e.action === 'reload config' && e.outcome === 'ok')) break;
      await new Promise((x) => setTimeout(x, 50));
    }
    for (let i = 0; i < 200 && !(await fetch(d.url + '/api/v1/health').then((r) => r.ok, () => false)); ++i)
      await new Promise((x) => setTimeout(x, 50));
    await page.reload();
    await partner.waitFor();
    assert.deepEqual(await page.locator('.verdict .word').allTextContents(), ['PENDING', 'PENDING', 'PENDING']);
    assert.equal(await page.locator('#engine-state').textContent(), 'idle');
    await partner.tap();
    await page.getByText('Run 2 started: the 180° half of the pair with run 1.').waitFor();
    assert.equal((await waitRunEnd(d, 2)).state, 'completed');
    await page.locator('.verdict .word').filter({ hasText: /PASS|FAIL/ }).first().waitFor({ timeout: 15000 });
    const run2 = await api(d, 'GET', '/api/v1/sweeps/2');
    assert.deepEqual(run2.sweeps.map((s) => [s.channel, s.orientation_deg]), [['A', 180], ['C', 180], ['G', 180]]);
    const word = { pass: 'PASS', fail: 'FAIL', no_verdict: 'NO VERDICT', review: 'REVIEW' };
    const dets = run2.sweeps.map((s) => run2.determinations.filter((x) => x.serial === s.device).reduce((a, b) => (b.id > a.id ? b : a)));
    for (const det of dets) assert.equal(det.kind, 'reversal');
    assert.deepEqual(await page.locator('.verdict .word').allTextContents(), dets.map((x) => word[x.state]));
    // Slot G holds the 2 deg reject: FAIL by its pair, never PASS.
    assert.equal(await page.locator('.verdict[data-slot="G"] .word').textContent(), 'FAIL');
    for (const tile of await page.locator('.verdict').all()) assert.ok(await onScreen(tile), 'every slot\'s result on screen without scrolling');
    assert.equal(run2.started_by, 'oda');
    await page.screenshot({ path: join(shots, 'bench-pair-result.png') });
    assert.deepEqual(await axeViolations(page), []);
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('an operator runs a two-axis campaign by touch: each remount prompt on screen, the magnitude judged per slot', async () => {
  const { d, context, page, problems } = await operatorAtTheBench();
  try {
    await page.getByRole('button', { name: /^Two-axis campaign/ }).tap();
    await scan(page, { B: 'CA-B', G: 'CA-G' });
    await page.locator('#start-lot').tap();
    await page.keyboard.type('L-CAMP');
    await page.fill('#start-part', 'MA-MAG');
    await page.selectOption('#start-profile', 'quick');
    await page.getByRole('button', { name: 'Start campaign' }).tap();
    // Three remounts (90, 180, 270 deg), each answered on the prompt by touch.
    const done = page.getByRole('button', { name: 'Done: remounted' });
    for (const at of [90, 180, 270]) {
      await page.getByRole('heading', { name: `Remount at ${at}°` }).waitFor({ timeout: 20000 });
      assert.ok(await onScreen(done), `the remount prompt at ${at} deg on screen`);
      if (at === 90) await page.screenshot({ path: join(shots, 'bench-campaign-remount.png') });
      await done.tap();
      await page.getByRole('heading', { name: `Remount at ${at}°` }).waitFor({ state: 'detached', timeout: 20000 });
    }
    let c;
    for (let i = 0; i < 600; ++i) {
      c = await api(d, 'GET', '/api/v1/campaigns/1');
      if (['completed', 'failed', 'aborted'].includes(c.state)) break;
      await new Promise((x) => setTimeout(x, 50));
    }
    assert.equal(c.state, 'completed');
    await page.locator('.verdict .word').filter({ hasText: /PASS|FAIL/ }).first().waitFor({ timeout: 15000 });
    assert.equal(await page.locator('.verdict[data-slot="G"] .word').textContent(), 'FAIL');
    assert.equal(await page.locator('.verdict[data-slot="B"] .word').textContent(), 'PASS');
    assert.match(await page.locator('.verdict[data-slot="G"] .detail').textContent(), /two-axis plan · magnitude/);
    for (const tile of await page.locator('.verdict').all()) assert.ok(await onScreen(tile), 'every slot\'s result on screen');
    await page.screenshot({ path: join(shots, 'bench-campaign-result.png') });
    // "Same devices again": one tap fills the slots, lot, part and profile as the last run had them.
    await page.getByRole('button', { name: 'Same devices again' }).tap();
    assert.equal(await page.locator('#dev-B').inputValue(), 'CA-B');
    assert.equal(await page.locator('#dev-G').inputValue(), 'CA-G');
    assert.equal(await page.locator('#dev-A').inputValue(), '');
    assert.equal(await page.locator('#start-lot').inputValue(), 'L-CAMP');
    assert.deepEqual(await axeViolations(page), []);
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('a run in real time: progress, time left and the live fit in large type, its figure over the whole profile', async () => {
  const d = await startDaemon([]);  // the embedded simulated bench in real time: the run lasts long enough to watch
  const { context, page, problems } = await openPage(browser, d.url, SCREEN, touch);
  try {
    await page.evaluate((t) => sessionStorage.setItem('tiltbench.token', t), d.token);
    await page.reload();
    await page.getByRole('heading', { name: 'Start', exact: true }).waitFor();
    await scan(page, { A: 'LV-1', B: 'LV-2' });
    await page.locator('#start-lot').tap();
    await page.keyboard.type('L-LIVE');
    await page.selectOption('#start-profile', 'quick');
    const svgs = [];
    page.on('request', (r) => { if (/\/plots\/fit\.svg/.test(r.url())) svgs.push(new URL(r.url())); });
    await page.getByRole('button', { name: 'Start sweep' }).tap();
    // The run replaces the form: its state, progress and time left.
    await page.locator('.bench-run .fit-value').waitFor({ timeout: 60000 });
    assert.match(await page.locator('.bench-run .fit-value').textContent(), /^E [+−]\d\.\d{3}°$/);
    const size = await page.locator('.bench-run .fit-value').evaluate((e) => parseFloat(getComputedStyle(e).fontSize));
    assert.ok(size >= 36, `the live E in ${size} px type`);
    assert.match(await page.locator('.bench-run .time-left').textContent(), /^about (\d+ min \d\d s|\d+ s) left$/);
    assert.match(await page.locator('.bench-run .figures').textContent(), /^point \d+ of 69 · target/);
    assert.equal(await page.locator('form.start').isVisible(), false, 'the form gives way to the run');
    // Pause (or Resume, when a slow settle paused it on a loaded machine) and Abort on screen, seen at one moment
    // (a progress event draws the buttons again) with the run's state.
    const seen = await page.evaluate(() => {
      const box = (b) => { const r = b && b.getBoundingClientRect(); return r ? { top: r.top, bottom: r.bottom, left: r.left, right: r.right } : null; };
      const buttons = [...document.querySelectorAll('.bench-run .run-controls button')];
      return { state: document.querySelector('.bench-run .big-state')?.textContent, buttons: buttons.map((b) => [b.textContent, box(b)]) };
    });
    assert.deepEqual(seen.buttons.map(([t]) => t).filter((t) => t !== 'Pause' && t !== 'Resume'), ['Abort run'], JSON.stringify(seen));
    for (const [name, b] of seen.buttons) assert.ok(b.top >= 0 && b.bottom <= SCREEN.height && b.right <= SCREEN.width, `${name} on screen: ${JSON.stringify(seen)}`);
    await page.locator('.live figure[data-state="drawn"] img').waitFor({ timeout: 30000 });
    // The figure spans the profile (-180..0 deg of quick), not only the points so far.
    assert.ok(svgs.some((u) => u.searchParams.get('from_deg') === '-180' && u.searchParams.get('to_deg') === '0'), svgs.map(String).join(' '));
    await page.screenshot({ path: join(shots, 'bench-live.png') });
    assert.deepEqual(await axeViolations(page), []);
    // The other device's fit: one tap.
    await page.getByRole('button', { name: 'LV-2', exact: true }).tap();
    await page.locator('.fit-device').filter({ hasText: 'LV-2' }).waitFor();
    await page.getByRole('button', { name: 'Abort run' }).tap();
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});

test('an engineer at a desk (1920x1080) answers the review queue, signs a determination, releases a lot, reads the control chart', async () => {
  const d = await startDaemon(['--virtual-time'], eightSlotConfig());
  const { context, page, problems } = await openPage(browser, d.url, { width: 1920, height: 1080 });
  try {
    await api(d, 'POST', '/api/v1/users', { name: 'erin', role: 'engineer', password: 'erin-password-1', full_name: 'Erin Engineer' });
    // RV1 in slot A (E 0.30, PASS), then retested in slot G (E 2.00): in review. Lots L-A..L-D for the part's chart.
    for (const [slot, lot] of [['A', 'L-RV'], ['G', 'L-RV']]) {
      const r = await api(d, 'POST', '/api/v1/sweeps', { devices: { [slot]: 'RV1', B: `OK-${lot}-${slot}` }, lot, part_number: 'MA-100', profile: 'quick' });
      assert.equal((await waitRunEnd(d, r.id)).state, 'completed');
    }
    for (const lot of ['L-C1', 'L-C2', 'L-C3']) {
      const r = await api(d, 'POST', '/api/v1/sweeps', { devices: { A: `${lot}-1`, B: `${lot}-2`, C: `${lot}-3` }, lot, part_number: 'MA-100', profile: 'quick' });
      await waitRunEnd(d, r.id);
    }
    await page.locator('#token-button').click();
    await page.fill('#signin-name', 'erin');
    await page.check('input[name="signin-kind"][value="password"]');
    await page.fill('#signin-secret', 'erin-password-1');
    await page.locator('#token-form button[type=submit]').click();
    await page.locator('#token-dialog').waitFor({ state: 'hidden' });
    // The queue: RV1's retest waits for review; the decided ones wait for a signature.
    await page.getByRole('link', { name: 'Review', exact: true }).click();
    await page.getByRole('heading', { level: 1, name: 'Review queue' }).waitFor();
    const reviewId = (await api(d, 'GET', '/api/v1/determinations?state=review')).determinations[0].id;
    await page.locator(`#review-note-${reviewId}`).waitFor();
    assert.deepEqual(await axeViolations(page), []);
    await page.screenshot({ path: join(shots, 'desk-review.png'), fullPage: true });
    await page.fill(`#review-note-${reviewId}`, 'slot G re-seated: the 2 deg is real');
    await page.getByRole('button', { name: 'Accept the result' }).click();
    await page.waitForFunction(() => !document.querySelector('form.review'));
    assert.equal((await api(d, 'GET', '/api/v1/determinations?state=review')).determinations.length, 0);
    // The accepted answer now waits for a signature: sign it from the queue.
    const unsigned = (await api(d, 'GET', '/api/v1/determinations?state=pass,fail&unsigned=1')).determinations;
    const answer = unsigned.find((x) => x.serial === 'RV1');
    assert.equal(answer.state, 'fail');
    await page.getByText(`Sign determination ${answer.id} (RV1, FAIL)`).click();
    await page.selectOption(`#sign-meaning-${answer.id}`, 'approved');
    await page.fill(`#sign-password-${answer.id}`, 'erin-password-1');
    await page.locator(`form.sign:has(#sign-password-${answer.id}) button[type=submit]`).click();
    await page.getByRole('heading', { level: 1, name: 'Review queue' }).waitFor();
    await page.waitForFunction((id) => !document.querySelector(`#sign-password-${id}`), answer.id);
    assert.equal((await api(d, 'GET', `/api/v1/determinations/${answer.id}`)).signatures[0].printed_name, 'Erin Engineer');
    // The lot's release page: members, yield, Cpk, histogram, and the release signed.
    await page.goto(d.url + '/lots/L-RV');
    await page.getByRole('heading', { name: 'Release' }).waitFor();
    assert.match(await page.locator('section[aria-labelledby="h-release"] .verdict-line').textContent(), /^Not released\./);
    await page.selectOption('#sign-meaning-lot', 'approved');
    await page.fill('#sign-comment-lot', 'released for shipment');
    await page.fill('#sign-password-lot', 'erin-password-1');
    await page.locator('form.sign:has(#sign-password-lot) button[type=submit]').click();
    await page.locator('section[aria-labelledby="h-release"] .verdict-line').filter({ hasText: /^Released: approved and unchanged since\./ }).waitFor();
    assert.equal((await api(d, 'GET', '/api/v1/lots/L-RV')).release.signatures[0].comment, 'released for shipment');
    await page.locator('figure[data-state="drawn"]').first().waitFor();
    assert.deepEqual(await axeViolations(page), []);
    await page.screenshot({ path: join(shots, 'desk-lot-release.png'), fullPage: true });
    // The part's control chart: individuals and moving range, their limits stated.
    await page.goto(d.url + '/parts/MA-100');
    await page.getByRole('heading', { name: 'E by sine_fit: 4 lots' }).waitFor();
    await page.locator('figure[data-state="drawn"] img[alt^="moving range chart of MA-100"]').waitFor();
    await page.locator('figure[data-state="drawn"] img[alt^="individuals chart of MA-100"]').waitFor();
    assert.match(await page.locator('section[aria-labelledby^="h-e-by-sine-fit"] p').first().textContent(), /^Centre [+−]\d\.\d{4}°, limits /);
    assert.deepEqual(await axeViolations(page), []);
    await page.screenshot({ path: join(shots, 'desk-control-chart.png'), fullPage: true });
    assert.deepEqual(problems, []);
  } finally { await context.close(); d.stop(); }
});
