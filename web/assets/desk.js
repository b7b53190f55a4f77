// The engineer's desk of the station web page (app.js has the helpers):
// a run, a device, a lot (its release), a part's control chart, the review
// queue, and the lab's home page.
'use strict';

// ---- a run -------------------------------------------------------------------

// A sweep's estimates; a pair's second sweep has its reversal first: its single-sweep estimates read this
// orientation alone (at 180 deg: -E plus the fixture offset), not the device's E.
function estimatesTable(estimates, paired) {
  const rows = paired ? [...estimates].sort((a, b) => (b.estimator === 'reversal') - (a.estimator === 'reversal')) : estimates;
  return table(['estimator', { label: 'E', num: true }, { label: 'u(E)', num: true }, { label: 'A (V)', num: true }, { label: 'B (V/g)', num: true }, 'notes'],
    rows.map((e) => ({
      class: e.ok ? null : 'failed',
      cells: [paired && e.estimator !== 'reversal' ? `${e.estimator} (this sweep alone)` : e.estimator, e.ok ? fmt.deg(e.misalignment_deg) : 'failed', e.ok ? fmt.num(e.uncertainty_deg) + '°' : '—', fmt.num(e.offset_v), fmt.num(e.sensitivity_v_per_g),
        [...new Set([e.informative === false ? 'uninformative' : '', ...(e.flags || []), ...((e.result && e.result.notes) || []), e.ok ? '' : (e.result && e.result.error) || ''].filter(Boolean))].join('; ')],
    })));
}

async function runPage(id, main) {
  document.title = `run ${id} · tiltbench`;
  const run = await get(`/api/v1/sweeps/${id}`);
  const rec = [
    ['state', ['paused', 'aborting'].includes(run.state) && run.progress?.reason ? `${run.state} (${run.progress.reason})` : run.state],
    ['started', fmt.time(run.started_utc)], ['station', run.station], ['fixture', run.fixture],
    ['lot', run.lot ? link(`/lots/${enc(run.lot)}`, run.lot) : '—'], ['part', run.part_number ? link(`/parts/${enc(run.part_number)}`, run.part_number) : '—'],
    ['judged', run.judged ? 'yes' : 'no (verdict: false)'], ['operator', run.operator || '—'], ['profile', `${run.profile} (${run.points_planned ?? '?'} points)`],
    ['inclinometer', `${run.inclinometer.model} ${run.inclinometer.serial || ''} (calibration due ${run.inclinometer.calibration_due || '—'})`],
    ['fixture instrument', `${run.fixture_instrument.model} ${run.fixture_instrument.serial || ''}`],
    ['software', `${run.software_version} (${run.git_commit})`], ['config hash', run.config_hash],
  ];
  if (run.calibration_override) rec.push(['calibration override', run.calibration_override]);
  put(main, 
    h('h1', {}, `Run ${id}`),
    h('div', { class: 'buttons' }, download(`/api/v1/sweeps/${id}/points.csv`, `run-${id}-points.csv`, 'Points (CSV)'),
      download(`/api/v1/sweeps/${id}`, `run-${id}.json`, 'Run (JSON)'), download(`/api/v1/sweeps/${id}/config`, `run-${id}-config.json`, 'Config (JSON)')),
    runSummary(run),
    h('details', { class: 'estimates-detail' }, h('summary', {}, 'Each device: every estimator, the figures, the certificate'),
      ...run.sweeps.map((s) => deviceOfRun(id, s, latestOf(run, s.device)))),
    section('Record', h('dl', { class: 'record' }, rec.map(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]))),
  );
}

// The run at a glance: a row a slot, its device's determination (the verdict: a pair's, a campaign's) with
// its value and U, or the sweep's status when it has none.
function runSummary(run) {
  const plan = (d, s) => (d ? `${d.kind.replace('_', '-')}${s.partner_sweep_id ? ` (with sweep ${s.partner_sweep_id})` : ''}` : s.partner_sweep_id ? 'reversal' : 'single');
  return section('Summary', table(['slot', 'device', 'plan', { label: 'value', num: true }, { label: 'U (k)', num: true }, 'result', 'why'],
    run.sweeps.map((s) => {
      const d = latestOf(run, s.device);
      const value = d && d.value_deg !== null ? `${d.quantity} ${fmt.deg(d.value_deg, 3)}` : 'no value';
      return {
        class: d ? STATE_CLASS[d.state] : null,
        cells: [s.channel, link(`/devices/${enc(s.device)}`, s.device), plan(d, s), value,
          d && d.U_deg !== null ? `± ${fmt.num(d.U_deg, 3)}° (k ${fmt.num(d.k, 2)})` : '—',
          h('span', { class: 'word' }, d ? STATE_WORD[d.state] : s.status.toUpperCase()),
          d ? (d.reason || (d.limit_deg !== null ? `|${d.quantity}| ≤ ${d.limit_deg}°, ${d.rule.replace('_', ' ')}` : '')) : (s.reason || '')],
      };
    }), { class: 'summary' }));
}

// The run's latest determination of a device (an engineer's review answer comes after the one it answers).
function latestOf(run, serial) {
  return (run.determinations || []).filter((x) => x.serial === serial).reduce((a, b) => (!a || b.id > a.id ? b : a), null);
}

// A determination's state as a person reads it, and its colour.
const STATE_WORD = { pass: 'PASS', fail: 'FAIL', no_verdict: 'NO VERDICT', pending: 'PENDING', review: 'REVIEW' };
const STATE_CLASS = { pass: 'pass', fail: 'fail', no_verdict: 'none', pending: 'none', review: 'review' };
function determinationText(d) {
  const value = d.value_deg === null ? '' : `${d.quantity} ${fmt.deg(d.value_deg)} ± ${fmt.num(d.u_deg)} (U ${fmt.num(d.U_deg)})`;
  const limit = d.limit_deg === null ? '' : `|${d.quantity}| ≤ ${d.limit_deg}°, ${d.rule.replace('_', ' ')}`;
  return [`${d.kind.replace('_', '-')} plan`, value, limit, d.reason].filter(Boolean).join(' · ');
}
function determinationLine(d) {
  return h('p', { class: `verdict-line ${STATE_CLASS[d.state]}` }, `${STATE_WORD[d.state]}: ${determinationText(d)}`,
    d.false_accept_probability !== null ? ` · false-accept probability ${d.false_accept_probability.toExponential(1)}` : '');
}

function deviceOfRun(runId, s, d) {
  const v = s.verdict;
  const kinds = ['fit', 'residuals', 'derivative', 'reciprocal'];
  let kind = 'fit';
  const holder = h('div', {});
  const show = () => put(holder, figure(`/api/v1/sweeps/${runId}/plots/${kind}.svg?device=${enc(s.device)}`, `${kind} of ${s.device}, run ${runId}`));
  const tabs = h('div', { class: 'tabs', role: 'group', 'aria-label': `Figure of ${s.device}` }, kinds.map((k) => h('button', {
    type: 'button', class: 'tab', 'aria-pressed': String(k === kind), onclick: (ev) => {
      kind = k;
      for (const b of tabs.children) b.setAttribute('aria-pressed', String(b === ev.currentTarget));
      show();
    },
  }, k)));
  const figures = s.points > 0;
  if (figures) show();
  return section(`${s.device} (slot ${s.channel}, ${s.orientation_deg}°)`,
    h('p', {}, link(`/devices/${enc(s.device)}`, 'device history'), ` · ${s.status} · ${pointsText(s)}`, s.reason ? ` · ${s.reason}` : '',
      s.partner_sweep_id ? ` · reversal partner sweep ${s.partner_sweep_id}` : ''),
    d ? determinationLine(d) : null,
    v ? h('p', { class: 'muted' }, `This sweep alone: ${v.pass ? 'within' : 'outside'} ${v.limit_deg}° by ${v.estimator}${v.reason ? ' · ' + v.reason : ''}${d ? ' (evidence; the determination above is the verdict)' : ''}`) : null,
    fixtureNote(s),
    judgedInPlaceNote(s),
    s.estimates.length ? estimatesTable(s.estimates, !!s.partner_sweep_id) : h('p', { class: 'muted' }, 'No estimates yet.'),
    figures ? [tabs, holder] : null,
    h('div', { class: 'buttons' }, download(`/api/v1/devices/${enc(s.device)}/certificate?sweep=${s.id}`, `certificate-${s.device}-sweep-${s.id}.html`, 'Certificate (HTML)')));
}

// "69 of 69 points", and how many were taken again and why (an outlier, or a knock while it was sampled: re-taken
// once, both readings are in the CSV; the causes from the estimates' "retaken").
function pointsText(s) {
  const planned = s.points_planned;
  if (planned == null) return `${s.points} of ? points`;
  if (s.points > planned) {
    const withRetaken = s.estimates.find((e) => e.result && Array.isArray(e.result.retaken));
    const again = withRetaken ? withRetaken.result.retaken : [];
    const causes = [...new Set(again.map((r) => (r.cause === 'vibration' ? 'a knock' : 'an outlier')))];
    const why = causes.length ? causes.join(', ') : 'an outlier or a knock';
    return `${planned} of ${planned} points, ${s.points - planned} taken again (${why}; both readings kept)`;
  }
  return `${s.points} of ${planned} points`;
}

// A sweep judged by another estimator than its part names (a nonlinearity term larger than u: docs/metrology.md).
function judgedInPlaceNote(s) {
  for (const e of s.estimates) {
    const j = e.result && e.result.judged_in_place_of;
    if (j) return h('p', { class: 'muted' }, `${j.why.charAt(0).toUpperCase()}${j.why.slice(1)} (in place of ${j.estimator}).`);
  }
  return null;
}

// A single sweep's word on the fixture offset: subtracted, or its bound carried in the budget.
function fixtureNote(s) {
  for (const e of s.estimates) {
    const terms = (e.result && e.result.budget && e.result.budget.terms) || [];
    const t = terms.find((x) => x.name === 'fixture offset (unmeasured)');
    if (t) return h('p', { class: 'muted' }, `Fixture offset not subtracted (${e.result.fixture_offset_not_applied || 'none measured'}): its bound is in the budget, u ${fmt.num(t.u_deg)}°.`);
  }
  return null;
}

// ---- a device ----------------------------------------------------------------

async function devicePage(serial, main) {
  document.title = `${serial} · tiltbench`;
  const [hist, vector, dets] = await Promise.all([get(`/api/v1/devices/${enc(serial)}/history?limit=200`), get(`/api/v1/devices/${enc(serial)}/vector`).catch(() => null),
    get(`/api/v1/devices/${enc(serial)}/determinations`).catch(() => null)]);
  const detRows = ((dets && dets.determinations) || []).map((d) => ({
    class: STATE_CLASS[d.state],
    cells: [String(d.id), d.lot ? link(`/lots/${enc(d.lot)}`, d.lot) : '—', fmt.time(d.decided_utc), d.kind, d.quantity, fmt.deg(d.value_deg), fmt.num(d.u_deg), fmt.num(d.U_deg),
      STATE_WORD[d.state], d.sweeps.join(', '), [d.supersedes ? `supersedes ${d.supersedes}` : '', d.reason].filter(Boolean).join(' · ')],
  }));
  const rows = hist.sweeps.map((s) => {
    const judge = s.verdict ? s.verdict.estimator : 'sine_fit';
    const e = s.estimates.find((x) => x.estimator === judge) || {};
    return {
      class: s.determination ? STATE_CLASS[s.determination.state] : null,
      cells: [link(`/runs/${s.run_id}`, String(s.run_id)), ...(lab ? [s.station] : []), fmt.time(s.started_utc), s.lot ? link(`/lots/${enc(s.lot)}`, s.lot) : '—', `${s.orientation_deg}°`, s.status,
        judge, fmt.deg(e.misalignment_deg), fmt.num(e.uncertainty_deg), fmt.num(e.offset_v), fmt.num(e.sensitivity_v_per_g), s.determination ? `${STATE_WORD[s.determination.state]} (${s.determination.id})` : '—', s.operator || '—'],
    };
  });
  put(main, 
    h('h1', {}, `Device ${serial}`),
    h('div', { class: 'buttons' }, download(`/api/v1/devices/${enc(serial)}/history.csv`, `${serial}-history.csv`, 'History (CSV)'),
      download(`/api/v1/devices/${enc(serial)}/history`, `${serial}-history.json`, 'History (JSON)'),
      download(`/api/v1/devices/${enc(serial)}/certificate`, `certificate-${serial}.html`, 'Certificate (HTML)')),
    detRows.length ? section('Determinations', table(['id', 'lot', 'decided', 'plan', 'quantity', { label: 'value', num: true }, { label: 'u °', num: true }, { label: 'U °', num: true }, 'result', 'sweeps', 'notes'], detRows)) : null,
    lab ? null : reviewCards((dets && dets.determinations) || [], () => devicePage(serial, main)),
    await signCard((dets && dets.determinations) || [], () => devicePage(serial, main)),
    section('E over time', figure(`/api/v1/devices/${enc(serial)}/plots/history.svg`, `history of ${serial}`)),
    vector && vector.vector ? section('Misalignment vector', h('p', {}, `E_x ${fmt.deg(vector.x && vector.x.misalignment_deg)}, E_y ${fmt.deg(vector.y && vector.y.misalignment_deg)}, |E| ${fmt.num(vector.vector.magnitude_deg)}° at ${fmt.num(vector.vector.direction_deg, 1)}°`)) : null,
    section('Sweeps', table(['run', ...(lab ? ['station'] : []), 'started', 'lot', 'orientation', 'status', 'estimator', { label: 'E', num: true }, { label: 'u(E) °', num: true }, { label: 'A (V)', num: true }, { label: 'B (V/g)', num: true }, 'determination', 'operator'], rows)),
  );
}

// An engineer's answer to each determination in review that nothing has superseded yet: accept the
// result as measured (the part's rule then judges it), or reject the measurement (no verdict: measure
// the device again) with a note saying why; audited by the service.
function reviewCards(dets, reload) {
  const superseded = new Set(dets.map((d) => d.supersedes).filter((x) => x != null));
  const open = dets.filter((d) => d.state === 'review' && !superseded.has(d.id));
  if (!open.length) return null;
  return section('Waiting for review', open.map((d) => {
    const note = h('textarea', { id: `review-note-${d.id}`, name: 'note', rows: '2', maxlength: '1024', placeholder: 'What you found (needed to reject)' });
    const hint = h('p', { class: 'muted' }, 'Accept: the value is right, the part’s rule judges it. Reject: the measurement is wrong (a mis-mount), no verdict until the device is measured again.');
    const out = h('div', { class: 'form-out', 'aria-live': 'polite' });
    const answer = (decision) => async (ev) => {
      ev.preventDefault();
      const body = { decision };
      if (note.value.trim()) body.note = note.value.trim();
      try {
        const r = await api('POST', `/api/v1/determinations/${d.id}/review`, body);
        put(out, message(`Determination ${r.id}: ${STATE_WORD[r.state]}.`, 'info'));
        await reload();
      } catch (e) {
        put(out, message(e.message));
      }
    };
    return h('form', { class: 'review', onsubmit: (ev) => ev.preventDefault() },
      h('p', {}, `Determination ${d.id} (lot ${d.lot}): ${determinationText(d)}`),
      hint, h('div', { class: 'field' }, h('label', { for: note.id }, 'Note'), note),
      h('div', { class: 'buttons' }, h('button', { type: 'button', onclick: answer('accept') }, 'Accept the result'),
        h('button', { type: 'button', class: 'danger', onclick: answer('reject') }, 'Reject the measurement')), out);
  }));
}

// The device's latest decided determination that nothing supersedes: its signatures (each with whether
// the record still matches what was signed) and, on a station, an engineer's electronic signature:
// a meaning, a comment and their password again (21 CFR Part 11 11.200).
async function signCard(dets, reload) {
  const superseded = new Set(dets.map((d) => d.supersedes).filter((x) => x != null));
  const latest = dets.find((d) => ['pass', 'fail', 'no_verdict'].includes(d.state) && !superseded.has(d.id));
  if (!latest) return null;
  const rec = await get(`/api/v1/determinations/${latest.id}`).catch(() => null);
  const list = signatureList((rec && rec.signatures) || []);
  if (lab) return section('Signatures', list);
  return section('Signatures', list, signForm(`/api/v1/determinations/${latest.id}/signatures`, String(latest.id),
    `Determination ${latest.id} (lot ${latest.lot}): ${determinationText(latest)}`, reload));
}

// Signatures as a table, each with whether the record still matches what was signed.
function signatureList(sigs) {
  return sigs.length
    ? table(['signed by', 'meaning', 'time (UTC)', 'comment', 'record'], sigs.map((g) => ({
      class: g.valid ? null : 'fail',
      cells: [`${g.printed_name} (${g.user}, ${g.role})`, g.meaning, fmt.time(g.signed_utc), g.comment || '—', g.valid ? 'matches' : 'CHANGED since signing: void'],
    })))
    : h('p', { class: 'muted' }, 'Not signed.');
}

// An engineer's electronic signature of a record (a determination, a lot's release): a meaning, a
// comment and their password again (21 CFR Part 11 11.200), POSTed to `path`; `key` names its fields.
function signForm(path, key, what, reload) {
  const meaning = h('select', { id: `sign-meaning-${key}`, name: 'meaning' },
    ['approved', 'reviewed', 'rejected'].map((m) => h('option', { value: m }, m)));
  const comment = h('input', { id: `sign-comment-${key}`, name: 'comment', maxlength: '1024', autocomplete: 'off' });
  const password = h('input', { id: `sign-password-${key}`, name: 'password', type: 'password', autocomplete: 'current-password', required: true });
  const out = h('div', { class: 'form-out', 'aria-live': 'polite' });
  return h('form', {
    class: 'sign', onsubmit: async (ev) => {
      ev.preventDefault();
      const body = { meaning: meaning.value, password: password.value };
      if (comment.value.trim()) body.comment = comment.value.trim();
      password.value = '';
      try {
        const r = await api('POST', path, body);
        put(out, message(`Signed ${r.signature.meaning} as ${r.signature.printed_name}.`, 'info'));
        await reload();
      } catch (e) {
        put(out, message(e.message));
      }
    },
  },
  what ? h('p', {}, what) : null,
  h('div', { class: 'field' }, h('label', { for: meaning.id }, 'Meaning'), meaning),
  h('div', { class: 'field' }, h('label', { for: comment.id }, 'Comment'), comment),
  h('div', { class: 'field' }, h('label', { for: password.id }, 'Your password, to sign'), password),
  h('div', { class: 'buttons' }, h('button', { type: 'submit' }, 'Sign')), out);
}

// ---- the review queue: what an engineer is waiting on ----------------------------------------------

async function reviewPage(_m, main) {
  document.title = 'review queue · tiltbench';
  const [review, none, unsigned] = await Promise.all([get('/api/v1/determinations?state=review'), get('/api/v1/determinations?state=no_verdict'),
    get('/api/v1/determinations?state=pass,fail&unsigned=1')]);
  const reload = () => reviewPage(_m, main);
  const row = (d) => ({
    class: STATE_CLASS[d.state],
    cells: [String(d.id), link(`/devices/${enc(d.serial)}`, d.serial), d.lot ? link(`/lots/${enc(d.lot)}`, d.lot) : '—', d.kind.replace('_', '-'),
      d.value_deg === null ? 'no value' : `${d.quantity} ${fmt.deg(d.value_deg, 3)}`, d.U_deg === null ? '—' : `± ${fmt.num(d.U_deg, 3)}°`,
      STATE_WORD[d.state], fmt.time(d.decided_utc), d.reason || '—'],
  });
  const heads = ['id', 'device', 'lot', 'plan', { label: 'value', num: true }, { label: 'U', num: true }, 'result', 'decided', 'why'];
  put(main,
    h('h1', {}, 'Review queue'),
    h('p', { class: 'hint' }, 'Each device\'s latest determination in its lot that an engineer is waiting on, newest first.'),
    review.determinations.length ? (lab ? section('Waiting for review', table(heads, review.determinations.map(row))) : reviewCards(review.determinations, reload))
      : section('Waiting for review', h('p', { class: 'muted' }, 'Nothing waits for review.')),
    section('No verdict', none.determinations.length ? table(heads, none.determinations.map(row)) : h('p', { class: 'muted' }, 'Every device has a verdict.'),
      h('p', { class: 'hint' }, 'No verdict: measure the device again (its reason says why).')),
    section('Awaiting signature', unsigned.determinations.length ? [table(heads, unsigned.determinations.map(row)),
      lab ? null : unsigned.determinations.slice(0, 20).map((d) => h('details', { class: 'sign-one' },
        h('summary', {}, `Sign determination ${d.id} (${d.serial}, ${STATE_WORD[d.state]})`),
        signForm(`/api/v1/determinations/${d.id}/signatures`, String(d.id), `${d.serial}, lot ${d.lot}: ${determinationText(d)}`, reload)))]
      : h('p', { class: 'muted' }, 'Every decided determination is signed.')));
}

// ---- a lot -------------------------------------------------------------------

// [name, value] pairs in the paper's order of the estimators (as every table of the service shows them).
const PAPER_ORDER = ['sine_fit', 'harmonic_fit', 'analytical_fit', 'differential', 'reciprocal_differential', 'reversal'];
function paperOrder(entries) {
  const rank = (n) => (PAPER_ORDER.indexOf(n) < 0 ? PAPER_ORDER.length : PAPER_ORDER.indexOf(n));
  return entries.sort((a, b) => rank(a[0]) - rank(b[0]) || a[0].localeCompare(b[0]));
}

async function lotPage(lot, main) {
  document.title = `lot ${lot} · tiltbench`;
  const [stats, devices] = await Promise.all([get(`/api/v1/lots/${enc(lot)}`), get(`/api/v1/lots/${enc(lot)}/devices.json`)]);
  const spec = stats.spec;
  const judging = spec.estimator || 'sine_fit';
  // Outliers of what the lot is judged on: the determinations' values, each with its own u.
  const outliers = new Set(((stats.judged && stats.judged.outliers) || []).map((o) => o.serial));
  const failures = new Set(spec.failures.map((f) => f.serial));
  // What the lot judges: its members' quantity (a two-axis part's magnitude or largest component), E by default.
  const counts = {};
  for (const d of devices.devices) if (d.determination) counts[d.determination.quantity] = (counts[d.determination.quantity] || 0) + 1;
  const quantity = Object.keys(counts).sort((a, b) => counts[b] - counts[a])[0] || 'E';
  const judged = { magnitude: '|E| (magnitude)', max_component: 'max(|E_x|, |E_y|)' }[quantity] || `|${quantity}|`;
  put(main, 
    h('h1', {}, `Lot ${lot}`),
    h('p', {}, stats.part_number ? ['part ', link(`/parts/${enc(stats.part_number)}`, stats.part_number), ' · '] : '', `${stats.devices} devices · ${stats.policy}`),
    h('div', { class: 'buttons' }, download(`/api/v1/lots/${enc(lot)}/devices.csv`, `lot-${lot}-devices.csv`, 'Devices (CSV)'),
      download(`/api/v1/lots/${enc(lot)}/devices.json`, `lot-${lot}-devices.json`, 'Devices (JSON)'), download(`/api/v1/lots/${enc(lot)}`, `lot-${lot}-statistics.json`, 'Statistics (JSON)')),
    h('div', { class: 'grid' },
      section('Against the spec', h('dl', { class: 'record' },
        [['judged by', judging], ['limit', spec.limit_deg === null ? '—' : `${judged} ≤ ${spec.limit_deg}°`], ['judged', `${spec.judged} (${spec.passed} passed)`],
          ['yield', fmt.pct(spec.yield)], ['Cpk', fmt.num(spec.cpk, 2)], ['failures', spec.failures.map((f) => f.serial).join(', ') || 'none'],
          ['unjudged', (spec.undecided || []).length ? spec.undecided.map((u) => `${u.serial} (${STATE_WORD[u.state].toLowerCase()})`).join(', ') : (spec.unjudged.join(', ') || 'none')],
          ['outliers', [...outliers].join(', ') || 'none']].map(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]))),
      section(`Histogram of ${quantity === 'E' ? 'E' : judged}, by ${judging}`, figure(`/api/v1/lots/${enc(lot)}/plots/histogram.svg`, `histogram of lot ${lot}`))),
    judgedCard(stats, judged),
    section('Estimators (evidence)', h('p', { class: 'hint' }, 'Each estimator on the sweep each device was judged by, compared at one orientation: '
      + 'a sweep at another (a pair\'s 180° half reads −E plus the fixture offset) is left out and counted. The verdicts use the values above.'),
    table(['estimator', 'devices', 'compared', { label: 'mean', num: true }, { label: 'sd', num: true }, { label: 'median', num: true }, { label: 'MAD', num: true }, { label: 'min', num: true }, { label: 'max', num: true }, 'outliers'],
      paperOrder(Object.entries(stats.estimators)).map(([name, e]) => ({ cells: [name, String(e.devices),
        e.orientation_deg === null ? '—' : `${name === 'reversal' ? (e.orientation_deg ? '90/270' : '0/180') : `${e.orientation_deg}°`}${e.left_out ? `, ${e.left_out} left out` : ''}`,
        fmt.deg(e.mean_deg), fmt.num(e.stddev_deg), fmt.deg(e.median_deg), fmt.num(e.mad_deg), fmt.deg(e.min_deg), fmt.deg(e.max_deg), e.outliers.map((o) => `${o.serial} (z ${o.z.toFixed(1)})`).join(', ') || '—'] })))),
    section('Devices', table(['device', 'run', ...(lab ? ['station'] : []), 'finished', 'plan', { label: 'value', num: true }, { label: 'u °', num: true }, 'result', 'operator', 'notes'], devices.devices.map((d) => {
      const det = d.determination;
      const value = det ? det.value_deg : d.misalignment_deg;
      const u = det ? det.u_deg : d.uncertainty_deg;
      const word = det ? STATE_WORD[det.state] : (d.verdict ? (d.verdict.pass ? 'PASS' : 'FAIL') : '—');
      return {
        class: det ? STATE_CLASS[det.state] : (d.verdict ? (d.verdict.pass ? 'pass' : 'fail') : null),
        cells: [link(`/devices/${enc(d.serial)}`, d.serial), link(`/runs/${d.run_id}`, String(d.run_id)), ...(lab ? [d.station] : []), fmt.time(d.finished_utc),
          det ? `${det.kind.replace('_', '-')} (${det.quantity})` : '—', fmt.deg(value), fmt.num(u), word, d.operator || '—',
          [outliers.has(d.serial) ? 'outlier' : '', failures.has(d.serial) ? 'out of spec' : '', det && !['pass', 'fail'].includes(det.state) ? det.reason : ''].filter(Boolean).join(', ')],
      };
    }))),
    releaseCard(lot, stats, () => lotPage(lot, main)),
    stats.retests.length ? section('Retests', table(['device', 'sweep used', 'earlier sweeps'], stats.retests.map((r) => ({ cells: [r.serial, String(r.used_sweep_id), r.earlier_sweep_ids.join(', ')] })))) : null,
  );
}

// The lot's release: its signatures (void once a member's record changed) and, on a station, an engineer's.
function releaseCard(lot, stats, reload) {
  const sigs = (stats.release && stats.release.signatures) || [];
  const released = sigs.some((g) => g.meaning === 'approved' && g.valid);
  const undecided = (stats.spec.undecided || []).length;
  return section('Release', h('p', { class: `verdict-line ${released ? 'pass' : 'none'}` },
    released ? 'Released: approved and unchanged since.' : 'Not released.',
    undecided ? ` ${undecided} member(s) undecided: release them once decided.` : ''),
  signatureList(sigs),
  lab ? null : signForm(`/api/v1/lots/${enc(lot)}/signatures`, 'lot', `Sign the release of lot ${lot}: ${stats.devices} devices, `
    + `${stats.spec.passed} of ${stats.spec.judged} passed, yield ${fmt.pct(stats.spec.yield)}, Cpk ${fmt.num(stats.spec.cpk, 2)}.`, reload));
}

// The lot's judged values (each decided member's determination) and their outliers, with the rule stated.
function judgedCard(stats, judged) {
  const j = stats.judged || {};
  const rule = stats.outlier_rule || {};
  return section('Judged values', h('dl', { class: 'record' },
    [['what', `${judged} of each decided device (its determination)`], ['devices', String(j.devices ?? 0)],
      ['mean ± sd', `${fmt.deg(j.mean_deg)} ± ${fmt.num(j.stddev_deg)}°`], ['median, MAD', `${fmt.deg(j.median_deg)}, ${fmt.num(j.mad_deg)}°`],
      ['range', `${fmt.deg(j.min_deg)} … ${fmt.deg(j.max_deg)}`],
      ['outliers', (j.outliers || []).map((o) => `${o.serial} (z ${o.z.toFixed(1)}, its u ${fmt.num(o.u_deg, 3)}°)`).join(', ') || 'none'],
      ['outlier rule', `${rule.method || ''}; flagged beyond |z| ${rule.threshold}, in a lot of ${rule.min_devices} or more. `
        + 'A value uncertain by its own u is not called an outlier of the process for it.']].map(([k, v]) => [h('dt', {}, k), h('dd', {}, v)])));
}

// ---- a part ------------------------------------------------------------------

// A part's lots as control charts (individuals and moving range), one pair per judging estimator and quantity.
async function partPage(part, main) {
  document.title = `part ${part} · tiltbench`;
  const trend = await get(`/api/v1/parts/${enc(part)}/lots`);
  const base = `/api/v1/parts/${enc(part)}/plots/trend.svg`;
  const charts = trend.charts.map((c) => {
    const q = `?judged_by=${enc(c.estimator)}&quantity=${enc(c.quantity)}`;
    return section(`${c.quantity} by ${c.estimator}: ${c.lots.length} lots`,
      h('p', {}, c.ucl_deg === null ? 'Control limits from two lots on.'
        : `Centre ${fmt.deg(c.centre_deg)}, limits ${fmt.deg(c.lcl_deg)} … ${fmt.deg(c.ucl_deg)} (centre ± 2.66 MR̄, MR̄ ${fmt.num(c.mr_bar_deg)}°); `
          + `moving range limit ${fmt.num(c.mr_ucl_deg)}°. Beyond: ${[...c.outside, ...c.mr_outside.map((l) => `${l} (moving range)`)].join(', ') || 'none'}.`),
      h('div', { class: 'grid' }, figure(base + q, `individuals chart of ${part}, ${c.quantity} by ${c.estimator}`),
        figure(`${base}${q}&chart=moving_range`, `moving range chart of ${part}, ${c.quantity} by ${c.estimator}`)));
  });
  const beyond = new Set(trend.charts.flatMap((c) => c.outside));
  put(main,
    h('h1', {}, `Part ${part}`),
    h('p', {}, trend.limit_deg === null ? 'No spec limit for this part on this station.' : `Spec: |E| ≤ ${trend.limit_deg}°`),
    h('div', { class: 'buttons' }, download(`/api/v1/parts/${enc(part)}/lots`, `part-${part}-lots.json`, 'Lots (JSON)'),
      download(base, `part-${part}-trend.svg`, 'Control chart (SVG)')),
    charts.length ? charts : section('Control chart', h('p', { class: 'muted' }, 'No lot of this part has a judged value yet.')),
    section('Lots', table(['lot', 'first sweep', 'judged by', 'devices', { label: 'mean', num: true }, { label: 'sd', num: true }, { label: 'yield', num: true }, { label: 'Cpk', num: true }, 'control'],
      trend.lots.map((l) => ({ class: beyond.has(l.lot) ? 'fail' : null,
        cells: [link(`/lots/${enc(l.lot)}`, l.lot), fmt.time(l.first_utc), `${l.quantity} by ${l.estimator || '—'}`, String(l.devices), fmt.deg(l.mean_deg), fmt.num(l.stddev_deg), fmt.pct(l.yield), fmt.num(l.cpk, 2),
          beyond.has(l.lot) ? 'beyond a limit' : ''] })))),
  );
}

// ---- the lab's home page (tiltbenchd --central) -------------------------------------

async function labPage(_m, main) {
  document.title = 'tiltbench lab';
  const [info, runs, lots] = await Promise.all([get('/api/v1/station'), get('/api/v1/sweeps?limit=12'), get('/api/v1/lots?limit=12')]);
  put(main,
    h('h1', {}, 'Lab database'),
    h('p', {}, `Every station's records, read from ${info.database}. Runs are numbered by the lab.`),
    section('Stations', info.stations.length ? table(['station', { label: 'runs', num: true }, 'last run', 'sending since'],
      info.stations.map((st) => ({ cells: [st.station, String(st.runs), fmt.time(st.last_run_utc), fmt.time(st.first_seen_utc)] })))
      : h('p', { class: 'muted' }, 'No station has sent anything yet.')),
    lotsCard(lots.lots), recentRuns(runs.runs));
}

