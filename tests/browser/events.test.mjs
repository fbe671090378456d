// The page's event-stream reader (server/web/js/api.js) under node's test runner: events split
// across chunks, a connection that drops before `done`, and the resume with Last-Event-ID.
import { test } from 'node:test';
import assert from 'node:assert/strict';

const storage = new Map();
globalThis.sessionStorage = {
  getItem: (k) => storage.get(k) ?? null,
  setItem: (k, v) => storage.set(k, String(v)),
  removeItem: (k) => storage.delete(k),
};

const { followEvents, setApiKey, ProblemError } = await import('../../server/web/js/api.js');

/** A response whose body yields `chunks` and then ends. */
function streamOf(chunks, status = 200) {
  const body = new ReadableStream({
    start(controller) {
      for (const c of chunks) controller.enqueue(new TextEncoder().encode(c));
      controller.close();
    },
  });
  return new Response(body, { status, headers: { 'content-type': 'text/event-stream' } });
}

test('a dropped stream resumes after the last event it delivered', async () => {
  setApiKey('ak_test');
  const requests = [];
  const answers = [
    // Event 2 arrives split in the middle of a line and of its data; the stream then drops.
    streamOf([
      ': keep-alive\n\n',
      'id: 1\nevent: status\ndata: {"status":"running","attempt":1}\n\n',
      'id: 2\nevent: progress\ndata: {"stage":"flat',
      'ten","fraction":0.5}\n\n',
    ]),
    streamOf([
      'id: 3\nevent: progress\ndata: {"stage":"lattice","fraction":1}\n\n',
      'event: done\ndata: {"id":"j","status":"succeeded"}\n\n',
    ]),
  ];
  globalThis.fetch = async (url, init) => {
    requests.push({ url, headers: init.headers });
    return answers.shift();
  };
  const seen = [];
  const done = await followEvents('j', { onEvent: (e) => seen.push(e) });
  assert.deepEqual(done, { id: 'j', status: 'succeeded' });
  assert.deepEqual(seen.map((e) => [e.id, e.type]), [[1, 'status'], [2, 'progress'], [3, 'progress']]);
  assert.equal(seen[1].data.stage, 'flatten');
  assert.equal(requests.length, 2);
  assert.equal(requests[0].headers.get('Last-Event-ID'), null);
  assert.equal(requests[1].headers.get('Last-Event-ID'), '2');
  for (const r of requests) {
    assert.equal(r.url, '/v1/jobs/j/events');
    assert.equal(r.headers.get('Authorization'), 'Bearer ak_test');
  }
});

test('a 4xx answer is not retried', async () => {
  setApiKey('ak_test');
  let calls = 0;
  globalThis.fetch = async () => {
    calls += 1;
    return new Response(JSON.stringify({ status: 404, code: 'not_found', detail: 'no such job' }), {
      status: 404, headers: { 'content-type': 'application/problem+json' },
    });
  };
  await assert.rejects(followEvents('j', { onEvent: () => {} }), (e) => e instanceof ProblemError && e.code === 'not_found');
  assert.equal(calls, 1);
});
