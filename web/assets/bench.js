// The bench screen: the station's home page, what an operator runs a shift
// on at a 1024x600 touch screen (app.js has the helpers). Idle, it is the
// start form laid out as the fixture is (a field per slot, a barcode
// scanner's Enter moves to the next), a plan (a single sweep, a reversal
// pair with the page prompting the remount and starting the 180 deg
// partner, a two-axis campaign whose remounts the station prompts), and
// Start always on screen; beside it the last run's result, one big word per
// slot from the determinations. Once started it is the run: progress, time
// left from the station's measured pace, the live fit in large type, the
// prompt when there is one. After a reload it shows the station's state as
// the station says it, and its last run.
'use strict';

const PLAN_KEY = 'tiltbench.plan';  // sessionStorage: the reversal pair whose first half this tab started
const PLANS = [
  ['single', 'Single sweep', 'one sweep at 0°'],
  ['reversal', 'Reversal pair', '0°, remount, 180°: the fixture offset cancels'],
  ['campaign', 'Two-axis campaign', '0°, 90°, 180°, 270°: E_x, E_y and the vector'],
];

// Every engine state between a start and a run's end (engine.hpp's State), and the runs list's "running".
const ACTIVE = ['preflight', 'moving', 'settling', 'sampling', 'analysing', 'paused', 'running', 'prompting'];
const active = (s) => ACTIVE.includes(s);

function duration(s) {
  if (!(s >= 0) || !Number.isFinite(s)) return '—';
  const m = Math.floor(s / 60), r = Math.round(s % 60);
  return m ? `${m} min ${String(r).padStart(2, '0')} s` : `${r} s`;
}

// The first half of a reversal pair waiting for its partner: a completed run at 0 or 90 deg whose every
// determination is pending for its pair (the station's own state, also after a reload).
// Or one this tab started as the first half of a pair (a part judged by single sweeps may be measured so too).
function partnerDue(run) {
  if (!run || run.state !== 'completed' || run.sweeps.some((s) => s.partner_sweep_id)) return false;
  const dets = run.determinations || [];
  const orientation = run.sweeps.length ? run.sweeps[0].orientation_deg : 0;
  if (orientation !== 0 && orientation !== 90) return false;
  let mine = null;
  try { mine = JSON.parse(sessionStorage.getItem(PLAN_KEY) || 'null'); } catch { mine = null; }
  return (mine && mine.first === run.id) || (dets.length > 0 && dets.every((d) => d.state === 'pending' && d.kind === 'reversal'));
}

async function stationPage(_m, main) {
  document.title = 'tiltbench station';
  const [station, runs] = await Promise.all([get('/api/v1/station'), get('/api/v1/sweeps?limit=12')]);
  document.getElementById('station-name').textContent = station.name;
  showState(station.state);
  preferPin = true;
  const bench = { station, progress: station.progress || {}, last: null, runs: runs.runs };
  if (runs.runs.length) bench.last = await get(`/api/v1/sweeps/${runs.runs[0].id}`).catch(() => null);

  const promptBox = h('section', { class: 'prompt card', 'aria-labelledby': 'h-prompt', hidden: true });
  const runBox = h('section', { class: 'card bench-run', 'aria-labelledby': 'h-run', hidden: true });
  const startBox = h('div', { class: 'bench-start' });
  const resultBox = h('section', { class: 'card bench-result', 'aria-labelledby': 'h-result', 'aria-live': 'polite' });
  const more = h('details', { class: 'bench-more' }, h('summary', {}, 'Drivers, recent runs and lots'));
  put(main, h('h1', { class: 'visually-hidden' }, `Station ${station.name}`), promptBox,
    h('div', { class: 'bench' }, h('div', { class: 'bench-main' }, runBox, startBox), resultBox), more);

  const form = startForm(bench, () => drawAll());
  put(startBox, form.element);
  const live = liveRun(bench, runBox);
  const prompt = promptCard(bench, promptBox);

  const drawResult = async () => {
    const run = bench.last;
    if (!run) { put(resultBox, h('h2', { id: 'h-result' }, 'Last run'), h('p', { class: 'muted' }, 'No run yet on this station.')); return; }
    put(resultBox, resultTiles(run, bench));
  };
  const drawMore = async () => {
    const [r, l] = await Promise.all([get('/api/v1/sweeps?limit=8'), get('/api/v1/lots?limit=8')]);
    put(more, h('summary', {}, 'Drivers, recent runs and lots'), driversCard(bench.station), recentRuns(r.runs), lotsCard(l.lots));
  };
  const drawAll = () => {
    const running = active(bench.progress.state) && bench.progress.run_id;
    runBox.hidden = !running;
    startBox.hidden = !!running;
    showState(bench.progress.state || 'idle');
    if (running) live.draw(); else form.refresh();
  };
  drawAll();
  drawResult().catch((e) => put(resultBox, message(e.message)));
  drawMore().catch(() => {});
  await prompt.load();

  const off = events.on(async (type, data) => {
    if (type === 'progress') {
      const before = bench.progress;
      bench.progress = data;
      if (active(data.state) !== active(before.state) || data.run_id !== before.run_id) drawAll();
      else if (active(data.state)) live.update();
      if (active(before.state) && !active(data.state) && data.run_id) {
        bench.last = await get(`/api/v1/sweeps/${data.run_id}`).catch(() => bench.last);
        drawAll();
        drawResult().catch((e) => put(resultBox, message(e.message)));
        drawMore().catch(() => {});
      } else if (data.run_id && data.run_id !== before.run_id) {
        put(resultBox, h('h2', { id: 'h-result' }, `Run ${data.run_id}`), h('p', { class: 'muted' }, 'Measuring: the results come at its end.'));
      }
    } else {
      prompt.event(type, data);
    }
  });
  leavePage = () => { off(); live.leave(); prompt.leave(); preferPin = false; };
}

// ---- the start form ------------------------------------------------------------------------------

function startForm(bench, changed) {
  const station = bench.station;
  const slots = station.dut_slots || [];
  const sims = station.simulated_duts || [];
  let plan = 'single';
  const planButtons = PLANS.map(([id, label, hint]) => h('button', {
    type: 'button', class: 'plan', 'aria-pressed': String(id === plan), 'data-plan': id,
    onclick: () => { plan = id; for (const b of planButtons) b.setAttribute('aria-pressed', String(b.dataset.plan === plan)); refreshStart(); },
  }, h('span', { class: 'plan-name' }, label), h('span', { class: 'plan-hint' }, hint)));
  const inputs = slots.map((s, i) => h('input', {
    id: `dev-${s.slot}`, name: `device-${s.slot}`, autocomplete: 'off', autocapitalize: 'characters', spellcheck: 'false',
    placeholder: sims[i] ? sims[i].name : 'scan or type', 'data-slot': s.slot, enterkeyhint: 'next',
    // A barcode scanner types the serial and Enter: the next slot, never the form's submit.
    onkeydown: (ev) => {
      if (ev.key !== 'Enter') return;
      ev.preventDefault();
      const next = inputs[i + 1] || lot;
      next.focus();
      if (next.select) next.select();
    },
  }));
  const slotGrid = h('div', { class: 'slots' },
    inputs.map((d, i) => h('label', { class: 'slot', for: d.id }, h('span', { class: 'slot-letter', 'aria-hidden': 'true' }, slots[i].slot),
      h('span', { class: 'visually-hidden' }, `slot ${slots[i].slot}`), d)));
  slotGrid.style.setProperty('--cols', String(Math.min(4, Math.max(1, slots.length))));  // CSSOM: the CSP allows no style attribute
  const lot = h('input', { id: 'start-lot', name: 'lot', autocomplete: 'off', required: true, enterkeyhint: 'next' });
  const parts = station.parts || [];
  const part = h('input', { id: 'start-part', name: 'part', list: 'known-parts', autocomplete: 'off', required: true, value: parts.length ? parts[0].part_number : '' });
  const known = h('datalist', { id: 'known-parts' }, parts.map((p) => h('option', { value: p.part_number }, `|E| ≤ ${p.max_abs_misalignment_deg}° by ${p.estimator}`)));
  const profile = h('select', { id: 'start-profile', name: 'profile' }, (station.profiles || []).map((p) =>
    h('option', { value: p.name, selected: p.name === station.default_profile }, `${p.name} (${p.angles_deg.length} points)`)));
  const judge = h('input', { id: 'start-judge', name: 'judge', type: 'checkbox', checked: true });
  const operator = h('input', { id: 'start-operator', name: 'operator', autocomplete: 'name', value: sessionStorage.getItem('tiltbench.operator') || '' });
  const customer = h('input', { id: 'start-customer', name: 'customer', autocomplete: 'organization' });
  const out = h('div', { class: 'form-out', 'aria-live': 'polite' });
  const field = (label, input, hint) => h('div', { class: 'field' }, h('label', { for: input.id }, label), input, hint ? h('span', { class: 'hint' }, hint) : null);
  const startButton = h('button', { type: 'submit', class: 'start-button' }, 'Start sweep');
  const again = h('button', { type: 'button', class: 'secondary', onclick: () => sameAgain() }, 'Same devices again');
  const clear = h('button', { type: 'button', class: 'secondary', onclick: () => { for (const d of inputs) d.value = ''; inputs[0]?.focus(); } }, 'Clear slots');
  const partner = h('div', { class: 'partner-due', hidden: true });

  // The last run's devices in their slots, its lot, part and profile: one tap.
  const sameAgain = () => {
    const run = bench.last;
    if (!run) return;
    for (const d of inputs) d.value = '';
    for (const s of run.sweeps) {
      const input = inputs.find((d) => d.dataset.slot === s.channel);
      if (input) input.value = s.device;
    }
    lot.value = run.lot || '';
    if (run.part_number) part.value = run.part_number;
    if ([...profile.options].some((o) => o.value === run.profile)) profile.value = run.profile;
    put(out, message(`Slots filled from run ${run.id}.`, 'info'));
  };
  const refreshStart = () => {
    startButton.textContent = { single: 'Start sweep', reversal: 'Start reversal pair', campaign: 'Start campaign' }[plan];
    again.disabled = !bench.last;
    const due = partnerDue(bench.last);
    partner.hidden = !due;
    if (due) put(partner, partnerCard(bench, out));
  };
  const body = () => {
    // Each serial in the slot it was typed in: {"G": "SN7"}, never shifted up into an empty slot.
    const devices = Object.fromEntries(inputs.map((d) => [d.dataset.slot, d.value.trim()]).filter(([, serial]) => serial));
    const b = { devices, lot: lot.value.trim(), part_number: part.value.trim(), profile: profile.value };
    if (operator.value.trim()) b.operator = operator.value.trim();
    if (customer.value.trim()) b.customer = customer.value.trim();
    if (!judge.checked) b.verdict = false;
    return b;
  };
  const element = h('form', {
    class: 'start card', 'aria-labelledby': 'h-start', onsubmit: async (ev) => {
      ev.preventDefault();
      const b = body();
      if (!Object.keys(b.devices).length) { put(out, message('Give at least one device serial (scan it into its slot).')); inputs[0]?.focus(); return; }
      if (!b.lot) { put(out, message('Give the lot.')); lot.focus(); return; }
      sessionStorage.setItem('tiltbench.operator', operator.value.trim());
      try {
        if (plan === 'campaign') {
          const r = await api('POST', '/api/v1/campaigns', { ...b, orientations: [0, 90, 180, 270] });
          put(out, message(`Campaign ${r.id} started: the station prompts each remount.`, 'info'));
        } else {
          const r = await api('POST', '/api/v1/sweeps', { ...b, orientation: 0 });
          if (plan === 'reversal') sessionStorage.setItem(PLAN_KEY, JSON.stringify({ first: r.id }));
          put(out, message(`Run ${r.id} started${plan === 'reversal' ? ': the 0° half of the pair' : ''}.`, 'info'));
        }
      } catch (e) {
        put(out, message(e.message));
      }
    },
  },
  h('h2', { id: 'h-start' }, 'Start'),
  h('div', { class: 'plans', role: 'group', 'aria-label': 'Plan' }, planButtons),
  partner,
  h('fieldset', { class: 'slot-set' }, h('legend', {}, 'Devices: scan each into its slot'), slotGrid),
  h('div', { class: 'row3' }, field('Lot', lot), field('Part', part), known, field('Profile', profile)),
  h('details', { class: 'start-more' }, h('summary', {}, 'More: operator, customer, no verdict'),
    field('Operator', operator, 'default: who is signed in'), field('Customer', customer),
    field('Judge against the spec', judge, 'unchecked: no verdict (recorded)')),
  out,
  h('div', { class: 'start-bar' }, again, clear, startButton));
  refreshStart();
  return { element, refresh: refreshStart };
}

// The first half of a reversal pair is done: remount at 180 deg, then its partner.
function partnerCard(bench, out) {
  const run = bench.last;
  const o = run.sweeps.length ? run.sweeps[0].orientation_deg : 0;
  const start = async () => {
    const devices = Object.fromEntries(run.sweeps.map((s) => [s.channel, s.device]));
    try {
      const r = await api('POST', '/api/v1/sweeps', { devices, lot: run.lot, part_number: run.part_number, profile: run.profile, orientation: o + 180, partner: run.id });
      sessionStorage.removeItem(PLAN_KEY);
      put(out, message(`Run ${r.id} started: the ${o + 180}° half of the pair with run ${run.id}.`, 'info'));
    } catch (e) {
      put(out, message(e.message));
    }
  };
  return h('div', { class: 'prompt remount', role: 'group', 'aria-labelledby': 'h-partner' },
    h('h3', { id: 'h-partner' }, `Reversal pair: remount at ${o + 180}°`),
    h('p', { class: 'prompt-text' }, `Run ${run.id} measured ${run.sweeps.map((s) => s.device).join(', ')} at ${o}°. ` +
      `Turn each device half a turn in its slot (the same slot), then start the ${o + 180}° half.`),
    h('div', { class: 'buttons big' }, h('button', { type: 'button', class: 'partner-start', onclick: start }, `Remounted at ${o + 180}°: start the partner`)));
}

// ---- the run in progress -------------------------------------------------------------------------

function liveRun(bench, box) {
  let shown = 0, device = null, figureBox = null, fitBox = null, lastDraw = 0, timer = null, drawing = false;
  const profileRange = () => {
    const p = (bench.station.profiles || []).find((x) => x.name === bench.progress.profile);
    return p && p.angles_deg.length ? [Math.min(...p.angles_deg), Math.max(...p.angles_deg)] : null;
  };
  const pace = () => {
    const p = bench.progress;
    if (p.point >= 3 && p.elapsed_s > 0) return p.elapsed_s / p.point;  // this run's own, once it has one
    return bench.station.timing ? bench.station.timing.seconds_per_point : null;
  };
  const drawFit = async () => {
    const p = bench.progress;
    if (!p.run_id || !device || drawing) return;
    drawing = true;
    try {
      const fit = await api('GET', `/api/v1/sweeps/${p.run_id}/fit.json?device=${enc(device)}`).catch(() => null);
      put(fitBox, fit ? [h('span', { class: 'fit-device' }, device), h('span', { class: 'fit-value' }, `E ${fmt.deg(fit.misalignment_deg, 3)}`),
        h('span', { class: 'fit-u' }, `± ${fmt.num(fit.uncertainty_deg, 3)}° (1σ), ${fit.points} points`)]
        : [h('span', { class: 'fit-device' }, device), h('span', { class: 'fit-u' }, 'the fit starts after a few points')]);
      if (figureBox) figureBox.reload();
    } finally {
      drawing = false;
    }
  };
  const throttledFit = () => {  // at most once a second: the figure re-analyses the points
    const now = Date.now();
    clearTimeout(timer);
    if (now - lastDraw < 1000) { timer = setTimeout(throttledFit, 1000 - (now - lastDraw)); return; }
    lastDraw = now;
    drawFit();
  };
  const figurePath = () => {
    const r = profileRange();
    return `/api/v1/sweeps/${bench.progress.run_id}/plots/fit.svg?device=${enc(device)}${r ? `&from_deg=${r[0]}&to_deg=${r[1]}` : ''}`;
  };
  const draw = () => {
    const p = bench.progress;
    if (shown !== p.run_id || !device) { shown = p.run_id; device = (p.devices || [])[0]; }
    const tabs = h('div', { class: 'tabs', role: 'group', 'aria-label': 'Device shown' }, (p.devices || []).map((d) => h('button', {
      type: 'button', class: 'tab', 'aria-pressed': String(d === device), onclick: () => { device = d; draw(); },
    }, d)));
    fitBox = h('p', { class: 'fit-live', 'aria-live': 'polite' });
    // The first progress of a run may come before its devices: no figure of no device (it would be a 404).
    figureBox = device ? figure(figurePath(), `fit of ${device} so far, run ${p.run_id}`) : null;
    if (figureBox) figureBox.classList.add('live-figure');
    // Pause and Abort first, beside the title: on screen whatever the status below says.
    put(box, h('div', { class: 'run-head' }, h('h2', { id: 'h-run' }, link(`/runs/${p.run_id}`, `Run ${p.run_id}`),
      ` · ${(p.devices || []).length} device(s) · profile ${p.profile || '—'}`), h('div', { class: 'buttons run-controls' })),
    h('div', { class: 'run-status' }), tabs, fitBox, h('div', { class: 'live' }, figureBox || h('p', { class: 'muted' }, 'The figure comes with the run\'s devices.')));
    update();
    drawFit();
  };
  const update = () => {
    const p = bench.progress;
    if (!device && (p.devices || []).length) return draw();  // its devices came after its first progress
    const total = p.points_total || 0, point = p.point || 0;
    const rate = pace();
    const left = rate && total ? (total - point) * rate : null;
    const status = box.querySelector('.run-status');
    if (!status) return;
    put(status,
      h('p', { class: 'big-state', 'data-state': p.state }, p.state),
      total ? h('div', { class: 'bar', role: 'progressbar', 'aria-label': 'points taken', 'aria-valuemin': '0', 'aria-valuemax': String(total), 'aria-valuenow': String(point) },
        h('div', { class: 'fill' })) : null,
      h('p', { class: 'figures' }, total ? `point ${point} of ${total} · ` : '', `target ${fmt.deg(p.target_deg, 1)} · angle ${fmt.deg(p.angle_deg, 2)} · `,
        h('span', { class: 'time-left' }, left === null ? 'time left: measuring the pace' : `about ${duration(left)} left`)),
      p.reason ? message(p.reason, ['failed', 'aborting'].includes(p.state) ? 'error' : 'info') : null);
    const fill = status.querySelector('.fill');
    if (fill) fill.style.width = `${total ? (100 * point) / total : 0}%`;
    put(box.querySelector('.run-controls'),
      p.state !== 'paused' ? h('button', { type: 'button', class: 'secondary', onclick: () => act('POST', `/api/v1/sweeps/${p.run_id}/pause`, {}) }, 'Pause') : null,
      p.state === 'paused' ? h('button', { type: 'button', onclick: () => act('POST', `/api/v1/sweeps/${p.run_id}/resume`, {}) }, 'Resume') : null,
      h('button', { type: 'button', class: 'danger', onclick: () => confirmAbort(p.run_id) }, 'Abort run'));
    throttledFit();
  };
  return { draw, update, leave: () => clearTimeout(timer) };
}

// ---- the result: one big word a slot ------------------------------------------------------------

function resultTiles(run, bench) {
  const ended = !active(run.state);
  const orientation = run.sweeps.length ? run.sweeps[0].orientation_deg : 0;
  const what = run.sweeps.some((s) => s.partner_sweep_id) ? `at ${orientation}°, with its reversal partner`
    : partnerDue(run) ? `the ${orientation}° half of a reversal pair, its partner to come` : `at ${orientation}°`;
  return [
    h('h2', { id: 'h-result' }, link(`/runs/${run.id}`, `Run ${run.id}`), ` · lot ${run.lot || '—'}`),
    h('p', { class: 'muted' }, `${run.state} · ${what} · ${fmt.time(run.started_utc)}`),
    ended ? null : h('p', { class: 'muted' }, 'Measuring: the results come at its end.'),
    h('div', { class: 'verdicts' }, run.sweeps.map((s) => {
      // The device's determination is its verdict (a pair's, a campaign's); a sweep without one says its status.
      const d = latestOf(run, s.device);
      const word = d ? STATE_WORD[d.state] : (s.status === 'completed' ? 'NO VERDICT' : s.status.toUpperCase());
      const cls = d ? STATE_CLASS[d.state] : 'none';
      const why = d ? (d.state === 'pending' ? `waits for its partner: ${d.reason}` : determinationText(d)) : (s.reason || '');
      return h('div', { class: `verdict ${cls}`, 'data-slot': s.channel },
        h('div', { class: 'serial' }, link(`/devices/${enc(s.device)}`, s.device), ` · slot ${s.channel}`),
        h('div', { class: 'word' }, word),
        h('div', { class: 'detail' }, why));
    })),
    bench && partnerDue(run) ? h('p', { class: 'hint' }, 'Remount at 180° and start the partner (left).') : null,
  ];
}

// ---- the operator's prompt (a manual fixture's tilt, a campaign's remount) -----------------------

function promptCard(bench, box) {
  let prompt = null, within = null, angle = null, timer = null;
  const answer = (action) => act('POST', `/api/v1/prompts/${prompt.id}`, { action });
  // Built once per prompt; each reading only updates the numbers (buttons stay put under a finger).
  const build = () => {
    clearInterval(timer);
    if (!prompt) { box.hidden = true; put(box); return; }
    box.hidden = false;
    if (prompt.kind === 'remount') {
      put(box,
        h('h2', { id: 'h-prompt' }, `Remount at ${prompt.orientation_deg}°`),
        h('p', { class: 'prompt-text' }, prompt.text),
        h('div', { class: 'buttons big' },
          h('button', { type: 'button', onclick: () => answer('done') }, 'Done: remounted'),
          h('button', { type: 'button', class: 'danger', onclick: () => answer('abort') }, 'Abort')));
      box.scrollIntoView({ block: 'start' });
      return;
    }
    put(box,
      h('h2', { id: 'h-prompt' }, 'Tilt the plate'),
      h('div', { class: 'angles' },
        h('div', { class: 'angle target' }, h('span', { class: 'label' }, 'target'), h('span', { class: 'value' }, fmt.deg(prompt.target_deg, 1))),
        h('div', { class: 'angle now' }, h('span', { class: 'label' }, 'now'), h('span', { class: 'value' }, '—'))),
      h('p', { class: 'direction', role: 'status' }, h('span', { class: 'words' }), h('span', { class: 'arrow', 'aria-hidden': 'true' })),
      h('div', { class: 'settle', role: 'progressbar', 'aria-label': 'settled', 'aria-valuemin': '0', 'aria-valuemax': '100', 'aria-valuenow': '0' },
        h('div', { class: 'fill' })),
      h('p', { class: 'hint' }, `within ±${prompt.tolerance_deg}° for ${prompt.settle_s} s takes the point by itself`),
      h('div', { class: 'buttons big' },
        h('button', { type: 'button', onclick: () => answer('done') }, 'Take point'),
        h('button', { type: 'button', class: 'secondary', onclick: () => act('POST', `/api/v1/sweeps/${bench.progress.run_id}/pause`, {}) }, 'Pause'),
        h('button', { type: 'button', class: 'danger', onclick: () => answer('abort') }, 'Abort')));
    update();
  };
  const update = () => {
    clearInterval(timer);
    if (!prompt || prompt.kind !== 'tilt' || box.hidden) return;
    const delta = angle === null ? null : prompt.target_deg - angle;
    const ok = delta !== null && Math.abs(delta) <= prompt.tolerance_deg;
    const held = ok && within ? (Date.now() - within) / 1000 : 0;
    const settled = Math.min(1, held / (prompt.settle_s || 1));
    const now = box.querySelector('.angle.now');
    now.className = `angle now ${delta === null ? '' : ok ? 'ok' : 'off'}`;
    now.querySelector('.value').textContent = angle === null ? '—' : fmt.deg(angle, 2);
    const dir = box.querySelector('.direction');
    dir.className = `direction ${ok ? 'ok' : 'off'}`;
    dir.querySelector('.words').textContent = delta === null ? 'waiting for the inclinometer'
      : ok ? 'hold still' : `tilt ${Math.abs(delta).toFixed(1)}° ${delta > 0 ? 'up (+)' : 'down (−)'}`;
    dir.querySelector('.arrow').textContent = delta === null || ok ? '' : delta > 0 ? ' ▲' : ' ▼';
    const bar = box.querySelector('.settle');
    bar.setAttribute('aria-valuenow', String(Math.round(settled * 100)));
    bar.querySelector('.fill').style.width = `${settled * 100}%`;
    if (ok && settled < 1) timer = setInterval(update, 200);
  };
  return {
    async load() {
      const current = await get('/api/v1/prompts/current').catch(() => null);
      if (current && current.id) { prompt = current; angle = current.angle_deg ?? null; }  // GET /prompts/current is the prompt itself
      build();
    },
    event(type, data) {
      if (type === 'prompt') {
        prompt = data;
        angle = data.angle_deg ?? null;
        within = null;
        build();
      } else if (type === 'prompt_reading' && prompt && data.id === prompt.id) {
        angle = data.angle_deg;
        const ok = Math.abs(prompt.target_deg - angle) <= prompt.tolerance_deg;
        if (ok && within === null) within = Date.now();
        if (!ok) within = null;
        update();
      } else if (type === 'prompt_closed' && prompt && data.id === prompt.id) {
        prompt = null;
        build();
      }
    },
    leave() { clearInterval(timer); },
  };
}
