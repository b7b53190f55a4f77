// The station web page of tiltbenchd: vanilla JavaScript, no library. One
// document for every page path; this script reads the path and draws the page
// from the REST API (/api/v1). Text from the API only ever goes into the page
// as text (textContent), never as HTML. Mutating requests carry a token (a
// session's from signing in, or one pasted in), kept in sessionStorage, as
// the Authorization header: no cookies, so no cross-site request can act
// with the operator's rights.
'use strict';

const TOKEN_KEY = 'tiltbench.token';
// The bench screen signs operators in by name and PIN: the dialog offers the PIN first there.
let preferPin = false;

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
  const kindRadio = form.querySelector(`input[name="signin-kind"][value="${preferPin ? 'pin' : 'password'}"]`);
  kindRadio.checked = true;
  kindRadio.dispatchEvent(new Event('change'));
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
  [/^\/review$/, (m, main) => reviewPage(m, main)],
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

// After every script of the page (bench.js, desk.js) has run: they define the pages.
document.addEventListener('DOMContentLoaded', start);
