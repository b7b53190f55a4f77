// The station web page of tiltbenchd: vanilla JavaScript, no library. One
// document for every page path; this script reads the path and draws the page
// from the REST API (/api/v1). Text from the API only ever goes into the page
// as text (textContent), never as HTML. Mutating requests carry a token (a
// session's from signing in, or one pasted in), kept in sessionStorage, as
// the Authorization header: no cookies, so no cross-site request can act
// with the operator's rights.
'use strict';

const TOKEN_KEY = 'tiltbench.token';

// ---- small helpers -----------------------------------------------------------

// h('td', {class: 'num'}, 'text', child...): an element; strings become text.
function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k === 'class') el.className = v;
    else if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'text') el.textContent = v;
    else el.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

const fmt = {
  deg(v, d = 4) { return v === null || v === undefined ? '—' : `${v >= 0 ? '+' : '−'}${Math.abs(v).toFixed(d)}°`; },
  num(v, d = 4) { return v === null || v === undefined ? '—' : Number(v).toFixed(d); },
  pct(v) { return v === null || v === undefined ? '—' : `${(v * 100).toFixed(1)} %`; },
  time(utc) { return utc ? utc.replace('T', ' ').replace(/\.\d+Z$/, 'Z') : '—'; },
};

function enc(s) { return encodeURIComponent(s); }

function link(path, text) {
  return h('a', { href: path, onclick: (ev) => { if (ev.button === 0 && !ev.ctrlKey && !ev.metaKey) { ev.preventDefault(); go(path); } } }, text);
}

function table(headers, rows, opts = {}) {
  const head = h('tr', {}, headers.map((c) => h('th', { scope: 'col', class: c.num ? 'num' : null }, c.label || c)));
  const body = rows.map((r) => h('tr', { class: r.class || null }, r.cells.map((c, i) =>
    h('td', { class: headers[i] && headers[i].num ? 'num' : null }, c))));
  return h('div', { class: 'table-wrap', tabindex: '0' },  // focusable: a table wider than the screen scrolls by keyboard too
    h('table', { class: opts.class || null }, opts.caption ? h('caption', {}, opts.caption) : null, h('thead', {}, head), h('tbody', {}, body)));
}

function section(title, ...children) {
  const id = 'h-' + title.toLowerCase().replace(/[^a-z0-9]+/g, '-');
  return h('section', { class: 'card', 'aria-labelledby': id }, h('h2', { id }, title), ...children);
}

// el's children replaced by these (null, undefined and false left out: the DOM would write "null").
function put(el, ...children) {
  el.replaceChildren(...children.flat(Infinity).filter((c) => c !== null && c !== undefined && c !== false));
  return el;
}

function message(text, kind = 'error') { return h('p', { class: `message ${kind}`, role: kind === 'error' ? 'alert' : 'status' }, text); }

// ---- the API -----------------------------------------------------------------

class ApiError extends Error {
  constructor(status, code, detail) { super(detail || code || `HTTP ${status}`); this.status = status; this.code = code; }
}

function authHeaders() {
  const t = sessionStorage.getItem(TOKEN_KEY);
  return t ? { Authorization: `Bearer ${t}` } : {};
}

async function request(method, path, body) {
  const opts = { method, headers: authHeaders() };
  if (body !== undefined) { opts.headers['Content-Type'] = 'application/json'; opts.body = JSON.stringify(body); }
  let res = await fetch(path, opts);
  if (res.status === 401 && await askToken(method === 'GET' ? 'This station asks who is reading: sign in.' : 'This needs someone signed in.')) {
    opts.headers = { ...opts.headers, ...authHeaders() };
    res = await fetch(path, opts);
  }
  return res;
}

async function api(method, path, body) {
  const res = await request(method, path, body);
  const text = await res.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  if (!res.ok) throw new ApiError(res.status, data && data.error, (data && data.detail) || text.slice(0, 300));
  return data;
}
const get = (path) => api('GET', path);

// An SVG figure of the API as an <img> (fetched with the token, shown from a blob: URL).
function figure(path, alt) {
  const img = h('img', { class: 'figure', alt, src: null });
  const box = h('figure', { class: 'plot' }, img);
  let url = null;
  box.reload = async () => {
    try {
      const res = await request('GET', path);
      if (!res.ok) {
        let detail = `HTTP ${res.status}`;
        try { detail = (await res.json()).detail || detail; } catch { /* not JSON */ }
        box.dataset.state = 'empty';
        put(box, h('figcaption', {}, `${alt}: ${detail}`));
        return;
      }
      const blob = new Blob([await res.text()], { type: 'image/svg+xml' });
      const next = URL.createObjectURL(blob);
      await new Promise((resolve) => { img.onload = resolve; img.onerror = resolve; img.src = next; });
      if (url) URL.revokeObjectURL(url);
      url = next;
      box.dataset.state = 'drawn';
      put(box, img);
    } catch (e) {
      put(box, h('figcaption', {}, `${alt}: ${e.message}`));
    }
  };
  box.reload();
  return box;
}

// A download of an API path through fetch (so it carries the token), saved under `name`.
function download(path, name, label) {
  return h('button', {
    type: 'button', class: 'secondary download', onclick: async (ev) => {
      const b = ev.currentTarget;
      try {
        const res = await request('GET', path);
        if (!res.ok) throw new Error(`HTTP ${res.status}`);
        const url = URL.createObjectURL(await res.blob());
        const a = h('a', { href: url, download: name });
        document.body.append(a);
        a.click();
        a.remove();
        setTimeout(() => URL.revokeObjectURL(url), 10000);
      } catch (e) {
        b.after(message(`${label}: ${e.message}`));
      }
    },
  }, label);
}

// ---- signing in ---------------------------------------------------------------
// A session token from POST /api/v1/sessions (name and password, or a bench
// PIN: an operator's rights), or a token pasted in; who it is, from
// GET /api/v1/sessions/current, labels the header's button.

const WHO_KEY = 'tiltbench.who';

function who() {
  try { return JSON.parse(sessionStorage.getItem(WHO_KEY) || 'null'); } catch { return null; }
}

async function learnWho() {
  const res = await fetch('/api/v1/sessions/current', { headers: authHeaders() });
  const data = await res.json().catch(() => null);
  if (!res.ok) throw new Error((data && data.detail) || `HTTP ${res.status}`);
  sessionStorage.setItem(WHO_KEY, JSON.stringify(data));
  updateTokenButton();
}

async function signIn(name, kind, secret) {
  const res = await fetch('/api/v1/sessions', {
    method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ name, [kind]: secret }),
  });
  const data = await res.json().catch(() => null);
  if (res.status === 404) throw new Error('This service has no sign-in: give a token.');
  if (!res.ok) throw new Error((data && data.detail) || `HTTP ${res.status}`);
  sessionStorage.setItem(TOKEN_KEY, data.token);
  sessionStorage.setItem(WHO_KEY, JSON.stringify({ name: data.name, role: data.role, acting_role: data.acting_role, via: data.via }));
  updateTokenButton();
}

async function useToken(token) {
  sessionStorage.setItem(TOKEN_KEY, token);
  sessionStorage.removeItem(WHO_KEY);
  try {
    await learnWho();
  } catch (e) {
    if (/404/.test(e.message)) { updateTokenButton(); return; }  // a service without people: the token is all there is
    sessionStorage.removeItem(TOKEN_KEY);
    updateTokenButton();
    throw e;
  }
}

async function signOut() {
  const w = who();
  if (w && (w.via === 'session' || w.via === 'pin_session'))
    await fetch('/api/v1/sessions/current', { method: 'DELETE', headers: authHeaders() }).catch(() => {});
  sessionStorage.removeItem(TOKEN_KEY);
  sessionStorage.removeItem(WHO_KEY);
  updateTokenButton();
}

function askToken(why) {
  const dialog = document.getElementById('token-dialog');
  const form = document.getElementById('token-form');
  const error = document.getElementById('signin-error');
  document.getElementById('token-why').textContent = why || 'Starting, pausing and answering prompts need someone signed in.';
  const name = document.getElementById('signin-name');
  const secret = document.getElementById('signin-secret');
  const token = document.getElementById('token-input');
  const w = who();
  name.value = w && w.name && w.name !== 'token-file' ? w.name : '';
  secret.value = '';
  token.value = '';
  error.hidden = true;
  return new Promise((resolve) => {
    form.onsubmit = async (ev) => {
      ev.preventDefault();
      const kind = form.querySelector('input[name="signin-kind"]:checked').value;
      try {
        if (token.value.trim() && !secret.value) await useToken(token.value.trim());
        else await signIn(name.value.trim(), kind, secret.value);
        dialog.onclose = null;
        dialog.close('save');
        resolve(true);
      } catch (e) {
        error.textContent = e.message;
        error.hidden = false;
        secret.value = '';
      }
    };
    dialog.onclose = () => { dialog.onclose = null; resolve(false); };
    dialog.returnValue = '';
    dialog.showModal();
    (name.value ? secret : name).focus();
  });
}

function updateTokenButton() {
  const b = document.getElementById('token-button');
  const w = who();
  const signed = sessionStorage.getItem(TOKEN_KEY);
  b.textContent = !signed ? 'Sign in' : w && w.name ? `${w.name} · ${w.acting_role}` : 'Token ✓';
  b.setAttribute('aria-label', !signed ? 'Sign in' : w && w.name ? `Signed in as ${w.name}, acting as ${w.acting_role}: sign out or change`
    : 'Token saved for this tab: change or forget it');
}

// ---- the event stream (fetch, so it carries the token; resumes after its last id) ----

const events = {
  handlers: new Set(),
  last: null,
  running: false,
  on(fn) { this.handlers.add(fn); return () => this.handlers.delete(fn); },
  async start() {
    if (this.running) return;
    this.running = true;
    for (;;) {
      try {
        const q = this.last === null ? '' : `?after=${this.last}`;
        const res = await fetch(`/api/v1/events${q}`, { headers: authHeaders() });
        if (!res.ok || !res.body) throw new Error(`HTTP ${res.status}`);
        setConnection(true);
        const reader = res.body.getReader();
        const decoder = new TextDecoder();
        let buffer = '';
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buffer += decoder.decode(value, { stream: true });
          let cut;
          while ((cut = buffer.indexOf('\n\n')) >= 0) {
            this.dispatch(buffer.slice(0, cut));
            buffer = buffer.slice(cut + 2);
          }
        }
      } catch (e) {
        /* reconnect below */
      }
      setConnection(false);
      await new Promise((r) => setTimeout(r, 1500));
    }
  },
  dispatch(block) {
    let id = null, type = 'message', data = '';
    for (const line of block.split('\n')) {
      if (line.startsWith(':')) continue;
      const colon = line.indexOf(':');
      const field = colon < 0 ? line : line.slice(0, colon);
      const value = colon < 0 ? '' : line.slice(colon + 1).replace(/^ /, '');
      if (field === 'id') id = Number(value);
      else if (field === 'event') type = value;
      else if (field === 'data') data += value;
    }
    if (id !== null) this.last = id;
    if (!data) return;
    let payload;
    try { payload = JSON.parse(data); } catch { return; }
    for (const fn of this.handlers) fn(type, payload);
  },
};

function setConnection(ok) { document.body.classList.toggle('offline', !ok); }

function showState(state) {
  const el = document.getElementById('engine-state');
  el.textContent = state;
  el.dataset.state = state;
}

// ---- routing -----------------------------------------------------------------

// The lab's central service (tiltbenchd --central) serves this page too:
// /api/v1/station says role "central"; then the home page is the lab's, the
// records have a station column, and what needs a bench (live events,
// prompts, starting runs) is not offered. Figures, points and certificates
// are the lab's copy of the station's.
let lab = false;

const routes = [
  [/^\/$/, (m, main) => (lab ? labPage(m, main) : stationPage(m, main))],
  [/^\/runs\/(\d+)$/, (m, main) => runPage(Number(m[1]), main)],
  [/^\/devices\/([^/]+)$/, (m, main) => devicePage(decodeURIComponent(m[1]), main)],
  [/^\/lots\/([^/]+)$/, (m, main) => lotPage(decodeURIComponent(m[1]), main)],
  [/^\/parts\/([^/]+)$/, (m, main) => partPage(decodeURIComponent(m[1]), main)],
];

let leavePage = null;

function go(path) {
  history.pushState(null, '', path);
  render();
}

async function render() {
  if (leavePage) { leavePage(); leavePage = null; }
  const main = document.getElementById('main');
  const path = location.pathname;
  for (const [re, page] of routes) {
    const m = path.match(re);
    if (!m) continue;
    put(main, h('p', { class: 'loading' }, 'Loading…'));
    try {
      await page(m, main);
    } catch (e) {
      put(main, h('h1', {}, 'Cannot show this page'), message(e.message));
    }
    main.focus({ preventScroll: true });
    return;
  }
  put(main, h('h1', {}, 'No such page'), message(`${path} is not a page of this station`), link('/', 'Back to the station'));
}

// ---- the station page --------------------------------------------------------

async function stationPage(_m, main) {
  document.title = 'tiltbench station';
  const [station, runs, lots] = await Promise.all([get('/api/v1/station'), get('/api/v1/sweeps?limit=8'), get('/api/v1/lots?limit=8')]);
  document.getElementById('station-name').textContent = station.name;
  showState(station.state);

  const progressBox = h('div', { class: 'progress-box' });
  const promptBox = h('section', { class: 'prompt card', 'aria-labelledby': 'h-prompt', hidden: true });
  const resultBox = h('div', { class: 'results', 'aria-live': 'polite' });
  const liveBox = h('div', { class: 'live' });
  const controls = h('div', { class: 'buttons run-controls' });

  const runCard = section('Run', progressBox, controls, liveBox);
  const lists = h('div', { class: 'grid' }, recentRuns(runs.runs), lotsCard(lots.lots));
  const refreshLists = async () => {
    const [r, l] = await Promise.all([get('/api/v1/sweeps?limit=8'), get('/api/v1/lots?limit=8')]);
    put(lists, recentRuns(r.runs), lotsCard(l.lots));
  };
  put(main, 
    h('h1', { class: 'visually-hidden' }, `Station ${station.name}`),
    promptBox,
    h('div', { class: 'grid' },
      h('div', {}, runCard, section('Result', resultBox)),
      h('div', {}, startForm(station), driversCard(station))),
    lists,
  );

  let progress = station.progress || {};
  let liveRun = 0;
  let liveFigure = null;
  let liveDevice = null;
  let lastDraw = 0;
  let drawTimer = null;

  const drawLive = () => {
    if (!progress.run_id || !liveFigure) return;
    const now = Date.now();
    if (now - lastDraw < 1000) {  // at most once a second: the figure re-analyses the points
      clearTimeout(drawTimer);
      drawTimer = setTimeout(drawLive, 1000 - (now - lastDraw));
      return;
    }
    lastDraw = now;
    liveFigure.reload();
  };

  const setupLive = () => {
    if (!progress.run_id || progress.run_id === liveRun) return;
    liveRun = progress.run_id;
    const devices = progress.devices || [];
    liveDevice = devices[0];
    const tabs = h('div', { class: 'tabs', role: 'group', 'aria-label': 'Device shown' }, devices.map((d) =>
      h('button', {
        type: 'button', class: 'tab', 'aria-pressed': String(d === liveDevice), onclick: (ev) => {
          liveDevice = d;
          for (const b of tabs.children) b.setAttribute('aria-pressed', String(b === ev.currentTarget));
          liveFigure.remove();
          liveFigure = figure(`/api/v1/sweeps/${liveRun}/plots/fit.svg?device=${enc(d)}`, `fit of ${d}, run ${liveRun}`);
          tabs.after(liveFigure);
        },
      }, d)));
    liveFigure = figure(`/api/v1/sweeps/${liveRun}/plots/fit.svg?device=${enc(liveDevice)}`, `fit of ${liveDevice}, run ${liveRun}`);
    put(liveBox, h('h3', {}, 'Fit so far ', link(`/runs/${liveRun}`, `(run ${liveRun})`)), tabs, liveFigure);
  };

  // Every engine state between a start and a run's end (engine.hpp's State), and the runs list's "running".
  const active = (s) => ['preflight', 'moving', 'settling', 'sampling', 'analysing', 'paused', 'running'].includes(s);

  const drawProgress = () => {
    showState(progress.state || 'idle');
    const total = progress.points_total || 0;
    const point = progress.point || 0;
    const running = active(progress.state);
    put(progressBox, 
      h('p', { class: 'big-state', 'data-state': progress.state || 'idle' }, running ? `${progress.state}` : (progress.run_id ? `run ${progress.run_id}: ${progress.state}` : 'idle: no run yet')),
      progress.run_id ? h('p', {}, `Run ${progress.run_id} · ${(progress.devices || []).join(', ')} · profile ${progress.profile || '—'}`) : null,
      total ? h('div', { class: 'bar', role: 'progressbar', 'aria-label': 'points taken', 'aria-valuemin': '0', 'aria-valuemax': String(total), 'aria-valuenow': String(point) },
        h('div', { class: 'fill', style: null })) : null,
      total ? h('p', { class: 'figures' }, `point ${point} of ${total} · target ${fmt.deg(progress.target_deg, 1)} · angle ${fmt.deg(progress.angle_deg, 2)} · ${Math.round(progress.elapsed_s || 0)} s`) : null,
      progress.reason ? message(progress.reason, ['failed', 'aborting'].includes(progress.state) ? 'error' : 'info') : null,
    );
    const fill = progressBox.querySelector('.fill');
    if (fill) fill.style.width = `${total ? (100 * point) / total : 0}%`;
    put(controls, 
      running && progress.state !== 'paused' ? h('button', { type: 'button', class: 'secondary', onclick: () => act('POST', `/api/v1/sweeps/${progress.run_id}/pause`, {}) }, 'Pause') : null,
      progress.state === 'paused' || progress.state === 'interrupted' ? h('button', { type: 'button', onclick: () => act('POST', `/api/v1/sweeps/${progress.run_id}/resume`, {}) }, 'Resume') : null,
      running ? h('button', { type: 'button', class: 'danger', onclick: () => confirmAbort(progress.run_id) }, 'Abort run') : null,
    );
  };

  // The result of the last run: a big PASS/FAIL per device, until the next start.
  const drawResult = async (runId) => {
    if (!runId) { put(resultBox, h('p', { class: 'muted' }, 'No run has ended yet.')); return; }
    const run = await get(`/api/v1/sweeps/${runId}`);
    if (active(run.state)) { put(resultBox, h('p', { class: 'muted' }, `Run ${runId} is in progress.`)); return; }
    put(resultBox, 
      h('p', {}, link(`/runs/${runId}`, `Run ${runId}`), ` · lot ${run.lot || '—'} · ${run.state} · ${fmt.time(run.started_utc)}`),
      h('div', { class: 'verdicts' }, run.sweeps.map((s) => {
        // The device's determination is its verdict (a pair's, a campaign's); a sweep without one says its status.
        const d = latestOf(run, s.device);
        const word = d ? STATE_WORD[d.state] : (s.status === 'completed' ? 'NO VERDICT' : s.status.toUpperCase());
        const cls = d ? STATE_CLASS[d.state] : 'none';
        return h('div', { class: `verdict ${cls}` },
          h('div', { class: 'serial' }, link(`/devices/${enc(s.device)}`, s.device), ` · slot ${s.channel}`),
          h('div', { class: 'word' }, word),
          h('div', { class: 'detail' }, d ? determinationText(d) : (s.reason || '')));
      })),
    );
  };

  drawProgress();
  setupLive();
  const lastRun = runs.runs.length ? runs.runs[0].id : 0;
  drawResult(active(progress.state) ? 0 : lastRun).catch((e) => put(resultBox, message(e.message)));
  if (active(progress.state)) put(resultBox, h('p', { class: 'muted' }, `Run ${progress.run_id} is in progress.`));

  // The prompt, for a touch screen at the bench.
  let prompt = null;
  let within = null;  // since when the angle has been within the tolerance (ms)
  let angle = null;
  let settleTimer = null;
  // Built once per prompt; each reading only updates the numbers (buttons stay put under a finger).
  const buildPrompt = () => {
    clearInterval(settleTimer);
    if (!prompt) { promptBox.hidden = true; put(promptBox); return; }
    promptBox.hidden = false;
    const answer = (action) => act('POST', `/api/v1/prompts/${prompt.id}`, { action });
    if (prompt.kind === 'remount') {
      put(promptBox,
        h('h2', { id: 'h-prompt' }, `Remount at ${prompt.orientation_deg}°`),
        h('p', { class: 'prompt-text' }, prompt.text),
        h('div', { class: 'buttons big' },
          h('button', { type: 'button', onclick: () => answer('done') }, 'Done: remounted'),
          h('button', { type: 'button', class: 'danger', onclick: () => answer('abort') }, 'Abort')));
      return;
    }
    put(promptBox,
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
        h('button', { type: 'button', class: 'secondary', onclick: () => act('POST', `/api/v1/sweeps/${progress.run_id}/pause`, {}) }, 'Pause'),
        h('button', { type: 'button', class: 'danger', onclick: () => answer('abort') }, 'Abort')));
    updatePrompt();
  };
  const updatePrompt = () => {
    clearInterval(settleTimer);
    if (!prompt || prompt.kind !== 'tilt' || promptBox.hidden) return;
    const delta = angle === null ? null : prompt.target_deg - angle;
    const ok = delta !== null && Math.abs(delta) <= prompt.tolerance_deg;
    const held = ok && within ? (Date.now() - within) / 1000 : 0;
    const settled = Math.min(1, held / (prompt.settle_s || 1));
    const now = promptBox.querySelector('.angle.now');
    now.className = `angle now ${delta === null ? '' : ok ? 'ok' : 'off'}`;
    now.querySelector('.value').textContent = angle === null ? '—' : fmt.deg(angle, 2);
    const dir = promptBox.querySelector('.direction');
    dir.className = `direction ${ok ? 'ok' : 'off'}`;
    dir.querySelector('.words').textContent = delta === null ? 'waiting for the inclinometer'
      : ok ? 'hold still' : `tilt ${Math.abs(delta).toFixed(1)}° ${delta > 0 ? 'up (+)' : 'down (−)'}`;
    dir.querySelector('.arrow').textContent = delta === null || ok ? '' : delta > 0 ? ' ▲' : ' ▼';
    const bar = promptBox.querySelector('.settle');
    bar.setAttribute('aria-valuenow', String(Math.round(settled * 100)));
    bar.querySelector('.fill').style.width = `${settled * 100}%`;
    if (ok && settled < 1) settleTimer = setInterval(updatePrompt, 200);
  };
  const current = await get('/api/v1/prompts/current').catch(() => null);
  if (current && current.id) { prompt = current; angle = current.angle_deg ?? null; }  // GET /prompts/current is the prompt itself
  buildPrompt();

  const off = events.on((type, data) => {
    if (type === 'progress') {
      const before = progress;
      progress = data;
      drawProgress();
      if (data.run_id && data.run_id !== before.run_id) {
        put(resultBox, h('p', { class: 'muted' }, `Run ${data.run_id} is in progress.`));
        setupLive();
      }
      if (data.point !== before.point || data.state !== before.state) drawLive();
      if (active(before.state) && !active(data.state)) {
        drawResult(data.run_id).catch((e) => put(resultBox, message(e.message)));
        refreshLists().catch(() => {});
      }
    } else if (type === 'prompt') {
      prompt = data;
      angle = data.angle_deg ?? null;
      within = null;
      buildPrompt();
    } else if (type === 'prompt_reading' && prompt && data.id === prompt.id) {
      angle = data.angle_deg;
      const ok = Math.abs(prompt.target_deg - angle) <= prompt.tolerance_deg;
      if (ok && within === null) within = Date.now();
      if (!ok) within = null;
      updatePrompt();
    } else if (type === 'prompt_closed' && prompt && data.id === prompt.id) {
      prompt = null;
      buildPrompt();
    }
  });
  leavePage = () => { off(); clearInterval(settleTimer); clearTimeout(drawTimer); };
}

async function act(method, path, body) {
  try {
    await api(method, path, body);
  } catch (e) {
    flash(e.message);
  }
}

function flash(text) {
  const m = message(text);
  m.classList.add('flash');
  document.body.append(m);
  setTimeout(() => m.remove(), 8000);
}

function confirmAbort(runId) {
  if (window.confirm(`Abort run ${runId}? Every point taken is kept.`)) act('POST', `/api/v1/sweeps/${runId}/abort`, {});
}

function startForm(station) {
  const slots = station.dut_slots || [];
  const sims = station.simulated_duts || [];
  const field = (label, input, hint) => h('div', { class: 'field' }, h('label', { for: input.id }, label), input, hint ? h('span', { class: 'hint' }, hint) : null);
  const deviceInputs = slots.map((s, i) => h('input', { id: `dev-${s.slot}`, name: `device-${s.slot}`, autocomplete: 'off', placeholder: sims[i] ? sims[i].name : 'serial', 'data-slot': s.slot }));
  const lot = h('input', { id: 'start-lot', name: 'lot', autocomplete: 'off', required: true });
  const parts = station.parts || [];
  const part = h('input', { id: 'start-part', name: 'part', list: 'known-parts', autocomplete: 'off', required: true, value: parts.length ? parts[0].part_number : '' });
  const known = h('datalist', { id: 'known-parts' }, parts.map((p) => h('option', { value: p.part_number }, `|E| ≤ ${p.max_abs_misalignment_deg}° by ${p.estimator}`)));
  const judge = h('input', { id: 'start-judge', name: 'judge', type: 'checkbox', checked: true });
  const profile = h('select', { id: 'start-profile', name: 'profile' }, (station.profiles || []).map((p) =>
    h('option', { value: p.name, selected: p.name === station.default_profile }, `${p.name} (${p.angles_deg.length} points)`)));
  const orientation = h('select', { id: 'start-orientation', name: 'orientation' }, [0, 90, 180, 270].map((o) => h('option', { value: String(o) }, `${o}°`)));
  const operator = h('input', { id: 'start-operator', name: 'operator', autocomplete: 'name', value: sessionStorage.getItem('tiltbench.operator') || '' });
  const out = h('div', { class: 'form-out', 'aria-live': 'polite' });
  const form = h('form', {
    class: 'start', onsubmit: async (ev) => {
      ev.preventDefault();
      // Each serial in the slot it was typed in: {"G": "SN7"}, never shifted up into an empty slot.
      const devices = Object.fromEntries(deviceInputs.map((d) => [d.dataset.slot, d.value.trim()]).filter(([, serial]) => serial));
      if (!Object.keys(devices).length) { put(out, message('Give at least one device serial.')); return; }
      const body = { devices, lot: lot.value.trim(), part_number: part.value.trim(), profile: profile.value, orientation: Number(orientation.value), operator: operator.value.trim() };
      if (!judge.checked) body.verdict = false;
      sessionStorage.setItem('tiltbench.operator', body.operator);
      try {
        const r = await api('POST', '/api/v1/sweeps', body);
        put(out, message(`Run ${r.id} started.`, 'info'));
      } catch (e) {
        put(out, message(e.message));
      }
    },
  },
  h('fieldset', {}, h('legend', {}, 'Devices (one serial per slot)'), deviceInputs.map((d, i) => field(`slot ${slots[i].slot}`, d))),
  field('Lot', lot), field('Part', part), known, field('Judge against the spec', judge, 'unchecked: no verdict (recorded)'), field('Profile', profile), field('Orientation on the plate', orientation), field('Operator', operator),
  h('div', { class: 'buttons' }, h('button', { type: 'submit' }, 'Start sweep')), out);
  return section('Start a sweep', form);
}

function driversCard(station) {
  return section('Drivers', table(['role', 'device', 'address', 'state', 'checks'], station.drivers.map((d) => ({
    cells: [d.role, `${d.make} ${d.model}`, d.address, d.connected ? 'connected' : 'not connected',
      d.checks.length ? h('ul', { class: 'checks' }, d.checks.map((c) => h('li', { class: c.ok ? 'ok' : 'bad' }, `${c.ok ? '✓' : '✗'} ${c.name}${c.detail ? ': ' + c.detail : ''}`))) : '—'],
  }))), station.last_error ? message(station.last_error) : null);
}

// A sweep's mark in a list: the state of the determination that used it (✓ pass, ✗ fail, else its word).
function stateMark(d) {
  if (!d) return '';
  return d.state === 'pass' ? ' ✓' : d.state === 'fail' ? ' ✗' : ` (${STATE_WORD[d.state].toLowerCase()})`;
}

function recentRuns(runs) {
  return section('Recent runs', runs.length ? table(['run', ...(lab ? ['station'] : []), 'started', 'lot', 'part', 'state', 'devices'], runs.map((r) => ({
    cells: [link(`/runs/${r.id}`, String(r.id)), ...(lab ? [r.station] : []), fmt.time(r.started_utc), r.lot ? link(`/lots/${enc(r.lot)}`, r.lot) : '—',
      r.part_number ? link(`/parts/${enc(r.part_number)}`, r.part_number) : '—', r.state,
      h('span', {}, r.sweeps.map((s, i) => [i ? ', ' : '', link(`/devices/${enc(s.device)}`, s.device), stateMark(s.determination)]))],
  }))) : h('p', { class: 'muted' }, 'No run yet.'));
}

function lotsCard(lots) {
  return section('Lots', lots.length ? table(['lot', 'part', 'devices', { label: 'yield', num: true }, 'last sweep'], lots.map((l) => ({
    cells: [link(`/lots/${enc(l.lot)}`, l.lot), l.part_number ? link(`/parts/${enc(l.part_number)}`, l.part_number) : '—', String(l.devices), fmt.pct(l.yield), fmt.time(l.last_utc)],
  }))) : h('p', { class: 'muted' }, 'No lot yet.'));
}

// ---- a run -------------------------------------------------------------------

function estimatesTable(estimates) {
  return table(['estimator', { label: 'E', num: true }, { label: 'u(E)', num: true }, { label: 'A (V)', num: true }, { label: 'B (V/g)', num: true }, 'notes'],
    estimates.map((e) => ({
      class: e.ok ? null : 'failed',
      cells: [e.estimator, e.ok ? fmt.deg(e.misalignment_deg) : 'failed', e.ok ? fmt.num(e.uncertainty_deg) + '°' : '—', fmt.num(e.offset_v), fmt.num(e.sensitivity_v_per_g),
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
    section('Record', h('dl', { class: 'record' }, rec.map(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]))),
    ...run.sweeps.map((s) => deviceOfRun(id, s, latestOf(run, s.device))),
  );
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
    s.estimates.length ? estimatesTable(s.estimates) : h('p', { class: 'muted' }, 'No estimates yet.'),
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
  const sigs = (rec && rec.signatures) || [];
  const list = sigs.length
    ? table(['signed by', 'meaning', 'time (UTC)', 'comment', 'record'], sigs.map((g) => ({
      class: g.valid ? null : 'fail',
      cells: [`${g.printed_name} (${g.user}, ${g.role})`, g.meaning, fmt.time(g.signed_utc), g.comment || '—', g.valid ? 'matches' : 'CHANGED since signing: void'],
    })))
    : h('p', { class: 'muted' }, 'Not signed.');
  if (lab) return section('Signatures', list);
  const id = latest.id;
  const meaning = h('select', { id: `sign-meaning-${id}`, name: 'meaning' },
    ['approved', 'reviewed', 'rejected'].map((m) => h('option', { value: m }, m)));
  const comment = h('input', { id: `sign-comment-${id}`, name: 'comment', maxlength: '1024', autocomplete: 'off' });
  const password = h('input', { id: `sign-password-${id}`, name: 'password', type: 'password', autocomplete: 'current-password', required: true });
  const out = h('div', { class: 'form-out', 'aria-live': 'polite' });
  const form = h('form', {
    class: 'sign', onsubmit: async (ev) => {
      ev.preventDefault();
      const body = { meaning: meaning.value, password: password.value };
      if (comment.value.trim()) body.comment = comment.value.trim();
      password.value = '';
      try {
        const r = await api('POST', `/api/v1/determinations/${id}/signatures`, body);
        put(out, message(`Signed ${r.signature.meaning} as ${r.signature.printed_name}.`, 'info'));
        await reload();
      } catch (e) {
        put(out, message(e.message));
      }
    },
  },
  h('p', {}, `Determination ${id} (lot ${latest.lot}): ${determinationText(latest)}`),
  h('div', { class: 'field' }, h('label', { for: meaning.id }, 'Meaning'), meaning),
  h('div', { class: 'field' }, h('label', { for: comment.id }, 'Comment'), comment),
  h('div', { class: 'field' }, h('label', { for: password.id }, 'Your password, to sign'), password),
  h('div', { class: 'buttons' }, h('button', { type: 'submit' }, 'Sign')), out);
  return section('Signatures', list, form);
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
  const est = stats.estimators[judging] || {};
  const outliers = new Set((est.outliers || []).map((o) => o.serial));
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
    section('Estimators', table(['estimator', 'devices', { label: 'mean', num: true }, { label: 'sd', num: true }, { label: 'median', num: true }, { label: 'MAD', num: true }, { label: 'min', num: true }, { label: 'max', num: true }, 'outliers'],
      paperOrder(Object.entries(stats.estimators)).map(([name, e]) => ({ cells: [name, String(e.devices), fmt.deg(e.mean_deg), fmt.num(e.stddev_deg), fmt.deg(e.median_deg), fmt.num(e.mad_deg), fmt.deg(e.min_deg), fmt.deg(e.max_deg), e.outliers.map((o) => `${o.serial} (z ${o.z.toFixed(1)})`).join(', ') || '—'] })))),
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
    stats.retests.length ? section('Retests', table(['device', 'sweep used', 'earlier sweeps'], stats.retests.map((r) => ({ cells: [r.serial, String(r.used_sweep_id), r.earlier_sweep_ids.join(', ')] })))) : null,
  );
}

// ---- a part ------------------------------------------------------------------

async function partPage(part, main) {
  document.title = `part ${part} · tiltbench`;
  const trend = await get(`/api/v1/parts/${enc(part)}/lots`);
  put(main, 
    h('h1', {}, `Part ${part}`),
    h('p', {}, trend.limit_deg === null ? 'No spec limit for this part on this station.' : `Spec: |E| ≤ ${trend.limit_deg}°`),
    h('div', { class: 'buttons' }, download(`/api/v1/parts/${enc(part)}/lots`, `part-${part}-lots.json`, 'Lots (JSON)'),
      download(`/api/v1/parts/${enc(part)}/plots/trend.svg`, `part-${part}-trend.svg`, 'Trend (SVG)')),
    section('Lot means over time', figure(`/api/v1/parts/${enc(part)}/plots/trend.svg`, `trend of part ${part}`)),
    section('Lots', table(['lot', 'first sweep', 'estimator', 'devices', { label: 'mean', num: true }, { label: 'sd', num: true }, { label: 'yield', num: true }, { label: 'Cpk', num: true }],
      trend.lots.map((l) => ({ cells: [link(`/lots/${enc(l.lot)}`, l.lot), fmt.time(l.first_utc), l.estimator, String(l.devices), fmt.deg(l.mean_deg), fmt.num(l.stddev_deg), fmt.pct(l.yield), fmt.num(l.cpk, 2)] })))),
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

// ---- start -------------------------------------------------------------------

function start() {
  updateTokenButton();
  document.getElementById('token-button').addEventListener('click', () => askToken());
  document.getElementById('token-cancel').addEventListener('click', () => document.getElementById('token-dialog').close('cancel'));
  document.getElementById('token-forget').addEventListener('click', async () => {
    await signOut();
    document.getElementById('token-dialog').close('cancel');
  });
  for (const r of document.querySelectorAll('input[name="signin-kind"]'))
    r.addEventListener('change', () => {
      const pin = r.value === 'pin' && r.checked;
      document.getElementById('signin-secret-label').textContent = pin ? 'PIN' : 'Password';
      document.getElementById('signin-secret').setAttribute('inputmode', pin ? 'numeric' : 'text');
    });
  if (sessionStorage.getItem(TOKEN_KEY) && !who()) learnWho().catch(() => {});
  document.getElementById('find').addEventListener('submit', (ev) => {
    ev.preventDefault();
    const v = document.getElementById('find-value').value.trim();
    if (v) go(`/${document.getElementById('find-kind').value}/${enc(v)}`);
  });
  window.addEventListener('popstate', render);
  get('/api/v1/station').then((s) => {
    lab = s.role === 'central';
    document.getElementById('station-name').textContent = s.name;
    showState(s.state);
  }).catch(() => {}).finally(() => {
    if (!lab) {
      events.on((type, data) => { if (type === 'progress') showState(data.state); });
      events.start();
    }
    render();
  });
}

start();
