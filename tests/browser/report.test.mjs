// The workbench's report tables (server/web/js/report.js) under node's test runner: every figure
// of a section is one row, including those inside a list of objects such as refinement.rounds.
import { test } from 'node:test';
import assert from 'node:assert/strict';

const { rows } = await import('../../server/web/js/report.js');

test('nested sections become dotted rows and lists of numbers stay one row', () => {
  const section = { stable: true, worst: { index: 3, position_mm: [1, 2, 3] } };
  assert.deepEqual(rows(section), [
    ['stable', true],
    ['worst.index', 3],
    ['worst.position_mm', [1, 2, 3]],
  ]);
});

test('a list of objects gets one row per figure of each item, by index', () => {
  const refinement = {
    rounds: [
      { round: 0, deviation_max: 5e-3 },
      { round: 1, deviation_max: 4e-4 },
    ],
    round_delivered: 1,
  };
  assert.deepEqual(rows(refinement), [
    ['rounds.0.round', 0],
    ['rounds.0.deviation_max', 5e-3],
    ['rounds.1.round', 1],
    ['rounds.1.deviation_max', 4e-4],
    ['round_delivered', 1],
  ]);
});
