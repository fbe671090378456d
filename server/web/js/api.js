// The service's HTTP API as the page uses it: the API key (this tab's sessionStorage only, sent
// as a bearer header, never in a URL), problem+json errors, downloads and the event stream.

const KEY_ITEM = 'auxetic.api_key';

export function apiKey() {
  return sessionStorage.getItem(KEY_ITEM);
}

export function setApiKey(key) {
  sessionStorage.setItem(KEY_ITEM, key);
}

export function forgetApiKey() {
  sessionStorage.removeItem(KEY_ITEM);
}

/** An error answer of the service: its problem document (RFC 9457), `field` when one is to blame. */
export class ProblemError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.code = problem.code || 'http_error';
    this.field = problem.field || null;
    this.problem = problem;
  }
}

async function problemOf(response) {
  let problem = {};
  try {
    problem = await response.json();
  } catch {
    problem = { title: response.statusText };
  }
  return new ProblemError(response.status, problem);
}

/** fetch with the key; a non-2xx answer throws its ProblemError. */
export async function request(path, { method = 'GET', body, headers = {}, signal } = {}) {
  const h = new Headers(headers);
  const key = apiKey();
  if (key) h.set('Authorization', `Bearer ${key}`);
  const response = await fetch(path, { method, body, headers: h, signal, cache: 'no-store' });
  if (!response.ok) throw await problemOf(response);
  return response;
}

export async function requestJson(path, options) {
  const response = await request(path, options);
  return response.status === 204 ? null : response.json();
}

/** A fresh idempotency key: 128 random bits as hex (crypto.randomUUID needs a secure context). */
export function newIdempotencyKey() {
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return 'wb-' + Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');
}

/** Saves an artifact: fetched with the key, handed to the browser as a file download. */
export async function download(href, name) {
  const blob = await (await request(href)).blob();
  const url = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = url;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

/**
 * Follows `GET /v1/jobs/{id}/events` until the `done` event, which it returns (the terminal
 * job). EventSource cannot send the bearer header, so this reads the stream with fetch and
 * parses the server-sent events itself; after a dropped connection it reconnects with
 * `Last-Event-ID` so no event is lost or repeated. `onEvent({type, id, data})` gets every
 * status and progress event.
 */
export async function followEvents(jobId, { onEvent, signal, lastEventId = null }) {
  let last = lastEventId;
  let failures = 0;
  for (;;) {
    if (signal?.aborted) return null;
    try {
      const headers = { Accept: 'text/event-stream' };
      if (last !== null) headers['Last-Event-ID'] = String(last);
      const response = await request(`/v1/jobs/${encodeURIComponent(jobId)}/events`, { headers, signal });
      const done = await readEvents(response.body, (event) => {
        if (event.id !== null) last = event.id;
        failures = 0;
        onEvent(event);
      });
      if (done) return done;
    } catch (e) {
      if (signal?.aborted) return null;
      // A 4xx will not get better by retrying; a dropped connection or a 5xx may.
      if (e instanceof ProblemError && e.status < 500) throw e;
      failures += 1;
    }
    await new Promise((resolve) => setTimeout(resolve, Math.min(500 * 2 ** failures, 8000)));
  }
}

/** Reads one event stream; returns the parsed `done` job, or null if the stream ended without it. */
async function readEvents(body, onEvent) {
  const reader = body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = '';
  let event = { type: 'message', id: null, data: [] };
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return null;
    buffer += value;
    let newline;
    while ((newline = buffer.search(/\r\n|\r|\n/)) >= 0) {
      const line = buffer.slice(0, newline);
      buffer = buffer.slice(newline + (buffer.startsWith('\r\n', newline) ? 2 : 1));
      if (line === '') {
        if (event.data.length > 0) {
          const data = JSON.parse(event.data.join('\n'));
          if (event.type === 'done') {
            await reader.cancel();
            return data;
          }
          onEvent({ type: event.type, id: event.id, data });
        }
        event = { type: 'message', id: null, data: [] };
        continue;
      }
      if (line.startsWith(':')) continue; // comment: the keep-alive
      const colon = line.indexOf(':');
      const field = colon < 0 ? line : line.slice(0, colon);
      let text = colon < 0 ? '' : line.slice(colon + 1);
      if (text.startsWith(' ')) text = text.slice(1);
      if (field === 'event') event.type = text;
      else if (field === 'data') event.data.push(text);
      else if (field === 'id') event.id = Number(text);
    }
  }
}
