// The workbench page: sign-in, the views (new design, jobs, one job) behind hash routes so a
// reload keeps the place, and the glue between the API and the views.
import {
  apiKey, setApiKey, forgetApiKey, request, requestJson, ProblemError, newIdempotencyKey, download, followEvents,
} from './api.js';
import { paramsForm, dropZone } from './form.js';
import { View3d, showSurface, showDesign, showLegend } from './viewer.js';
import { patternView } from './pattern.js';
import { showReport } from './report.js';

const STAGES = ['read', 'validate', 'orient', 'repair', 'flatten', 'lattice', 'optimize_3d', 'optimize_2d', 'simulate', 'export'];
const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);
const MESH_EXTENSIONS = ['.obj', '.stl', '.ply', '.gltf', '.glb'];

const $ = (id) => document.getElementById(id);
let openapi = null;
let form = null;
let tubeAccepted = false;
let chosenFile = null;
let pendingSubmission = null; // { signature, key } of a submission that got no answer yet
let analysisView = null;
let deployedView = null;
let lastAnalysis = null;
let jobWatch = null; // AbortController of the job page's event stream and timer
const listState = { tokens: [null], index: 0 };

function notice(text) {
  $('notice').textContent = text;
}

function errorText(e) {
  if (e instanceof ProblemError) return `${e.message} (${e.code})`;
  return `The service did not answer: ${e.message}`;
}

// --- routing ---------------------------------------------------------------------------

function route() {
  const hash = location.hash || '#/new';
  jobWatch?.abort();
  jobWatch = null;
  for (const v of document.querySelectorAll('.view')) v.hidden = true;
  $('session').hidden = !apiKey();
  if (!apiKey()) {
    $('view-sign-in').hidden = false;
    $('api-key').focus();
    return;
  }
  const job = hash.match(/^#\/jobs\/([0-9a-f-]+)$/);
  const section = job ? 'jobs' : hash === '#/jobs' ? 'jobs' : 'new';
  for (const a of document.querySelectorAll('[data-nav]')) {
    if (a.dataset.nav === section && !job) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  if (job) showJob(job[1]);
  else if (section === 'jobs') showJobs();
  else showNew();
}

// --- sign-in ---------------------------------------------------------------------------

async function signIn(event) {
  event.preventDefault();
  const input = $('api-key');
  const key = input.value.trim();
  $('api-key-error').textContent = '';
  setApiKey(key);
  try {
    await request('/v1/jobs?page_size=1');
    input.value = '';
    notice('');
    route();
  } catch (e) {
    forgetApiKey();
    $('api-key-error').textContent = e instanceof ProblemError && e.status === 401
      ? 'The service does not know this key.' : errorText(e);
    input.focus();
  }
}

function signOut() {
  forgetApiKey();
  notice('Signed out; the key is forgotten.');
  location.hash = '#/new';
  route();
}

// --- new design: file, parameters, feasibility, submission -------------------------------

async function ensureForm() {
  if (form) return;
  openapi = await (await fetch('/openapi.json')).json();
  form = paramsForm($('params-fields'), openapi);
  const submission = openapi.paths['/v1/jobs'].post.requestBody.content['multipart/form-data'].schema;
  const schema = submission.$ref ? openapi.components.schemas[submission.$ref.split('/').pop()] : submission;
  tubeAccepted = Boolean(schema.properties?.tube);
  $('tube-accepted').hidden = !tubeAccepted;
  if (tubeAccepted) $('mesh-file').accept += ',.json';
}

async function showNew() {
  $('view-new').hidden = false;
  try {
    await ensureForm();
  } catch (e) {
    $('submit-error').textContent = `The parameter form needs /openapi.json: ${errorText(e)}`;
  }
}

function chooseFile(file) {
  const name = file.name.toLowerCase();
  $('mesh-error').textContent = '';
  const isTube = name.endsWith('.json');
  if (isTube && !tubeAccepted) {
    $('mesh-error').textContent = 'This server does not accept tube descriptions yet; send a mesh.';
    return;
  }
  if (!isTube && !MESH_EXTENSIONS.some((ext) => name.endsWith(ext))) {
    $('mesh-error').textContent = `${file.name}: choose an OBJ, STL, PLY, glTF or GLB file${tubeAccepted ? ', or a tube description (JSON)' : ''}.`;
    return;
  }
  chosenFile = file;
  $('file-chosen').textContent = `${isTube ? 'Tube description' : 'Mesh'}: ${file.name} (${file.size.toLocaleString()} bytes)`;
}

function submissionBody() {
  form.clearErrors();
  $('mesh-error').textContent = '';
  $('submit-error').textContent = '';
  if (!chosenFile) {
    $('mesh-error').textContent = 'Choose a surface file first.';
    $('mesh-file').focus();
    return null;
  }
  if (form.invalid()) return null;
  const params = form.values();
  const body = new FormData();
  const part = chosenFile.name.toLowerCase().endsWith('.json') ? 'tube' : 'mesh';
  body.append(part, chosenFile, chosenFile.name);
  if (Object.keys(params).length > 0) {
    body.append('params', new Blob([JSON.stringify(params)], { type: 'application/json' }));
  }
  const signature = JSON.stringify([chosenFile.name, chosenFile.size, chosenFile.lastModified, params]);
  return { body, signature };
}

function showProblem(e) {
  if (e instanceof ProblemError && e.field) {
    if (e.field === 'mesh' || e.field === 'tube') {
      $('mesh-error').textContent = e.message;
      return;
    }
    if (form.showError(e.field, e.message)) return;
  }
  $('submit-error').textContent = errorText(e);
}

async function withBusy(button, work) {
  const buttons = [$('check'), $('submit')];
  buttons.forEach((b) => { b.disabled = true; });
  const label = button.textContent;
  button.textContent = `${label}…`;
  try {
    await work();
  } finally {
    buttons.forEach((b) => { b.disabled = false; });
    button.textContent = label;
  }
}

async function submitJob(event) {
  event.preventDefault();
  const submission = submissionBody();
  if (!submission) return;
  // One key per submission; a retry of the same file and parameters after no answer reuses
  // it, so the service answers with the job it may already have made.
  if (pendingSubmission?.signature !== submission.signature) {
    pendingSubmission = { signature: submission.signature, key: newIdempotencyKey() };
  }
  const key = pendingSubmission.key;
  await withBusy($('submit'), async () => {
    try {
      const job = await requestJson('/v1/jobs', {
        method: 'POST', body: submission.body, headers: { 'Idempotency-Key': key },
      });
      pendingSubmission = null;
      notice(`Submitted with Idempotency-Key ${key}.`);
      location.hash = `#/jobs/${job.id}`;
    } catch (e) {
      if (e instanceof ProblemError && e.status !== 409) pendingSubmission = null;
      showProblem(e);
    }
  });
}

function verdictText(analysis) {
  const scale = analysis.report.scale;
  const ratio = scale.ratio;
  if (analysis.feasible) return `feasible, ratio ${ratio.toFixed(2)} of ${scale.ratio_max}`;
  if (!scale.feasible) {
    return `infeasible: here it must grow ${ratio.toFixed(1)}x (relative to where it grows least; the linkage allows ${scale.ratio_max}x)`;
  }
  const below = analysis.report.repair?.vertices_below_epsilon;
  return below
    ? `infeasible: the repair left ${below} vertices with too little mean curvature`
    : 'infeasible: the surface cannot be inflated outwards everywhere';
}

function drawAnalysis() {
  if (!lastAnalysis) return;
  const legend = showSurface(analysisView, lastAnalysis, $('analysis-colour').value);
  showLegend($('analysis-legend'), legend);
}

async function checkFeasibility() {
  const submission = submissionBody();
  if (!submission) return;
  await withBusy($('check'), async () => {
    try {
      lastAnalysis = await requestJson('/v1/analyses', { method: 'POST', body: submission.body });
      $('analysis').hidden = false;
      const verdict = $('verdict');
      verdict.textContent = verdictText(lastAnalysis);
      verdict.className = `verdict ${lastAnalysis.feasible ? 'feasible' : 'infeasible'}`;
      analysisView ??= new View3d($('analysis-view'));
      drawAnalysis();
    } catch (e) {
      showProblem(e);
    }
  });
}

// --- job list --------------------------------------------------------------------------

async function showJobs() {
  $('view-jobs').hidden = false;
  const q = new URLSearchParams({ page_size: $('jobs-page-size').value });
  const status = $('jobs-status').value;
  const key = $('jobs-key').value.trim();
  if (status) q.set('status', status);
  if (key) q.set('idempotency_key', key);
  const token = listState.tokens[listState.index];
  if (token) q.set('page_token', token);
  const body = $('jobs-table').tBodies[0];
  try {
    const page = await requestJson(`/v1/jobs?${q}`);
    body.replaceChildren();
    for (const job of page.jobs) {
      const tr = body.insertRow();
      tr.insertCell().textContent = new Date(job.created_at).toLocaleString();
      tr.insertCell().textContent = `${job.mesh.file_name ?? '(unnamed)'}, ${job.mesh.faces} faces`;
      const status = document.createElement('span');
      status.className = `status ${job.status}`;
      status.textContent = job.status;
      const cell = tr.insertCell();
      cell.append(status);
      // A finished design whose deployment check proved nothing must not pass for one that did.
      if (job.verification && !job.verification.verified) {
        const mark = document.createElement('span');
        mark.className = 'status unverified';
        mark.textContent = 'not verified';
        mark.title = job.verification.warning ?? '';
        cell.append(' ', mark);
      }
      const a = document.createElement('a');
      a.href = `#/jobs/${job.id}`;
      a.textContent = job.id;
      tr.insertCell().append(a);
    }
    $('jobs-empty').hidden = page.jobs.length > 0;
    listState.tokens.length = listState.index + 1;
    if (page.next_page_token) listState.tokens.push(page.next_page_token);
    $('jobs-next').disabled = !page.next_page_token;
    $('jobs-first').disabled = listState.index === 0;
    $('jobs-page').textContent = page.jobs.length > 0 ? `Page ${listState.index + 1}` : '';
  } catch (e) {
    notice(errorText(e));
  }
}

// --- one job ---------------------------------------------------------------------------

function elapsedText(job) {
  const start = Date.parse(job.started_at ?? job.created_at);
  const end = job.finished_at ? Date.parse(job.finished_at) : Date.now();
  const s = Math.max(0, Math.round((end - start) / 1000));
  return `elapsed ${Math.floor(s / 60)} min ${String(s % 60).padStart(2, '0')} s`;
}

function stageRows() {
  const body = $('stages').tBodies[0];
  body.replaceChildren();
  for (const stage of STAGES) {
    const tr = body.insertRow();
    tr.dataset.stage = stage;
    const th = document.createElement('th');
    th.scope = 'row';
    th.textContent = stage.replace('_', ' ');
    tr.append(th);
    const bar = document.createElement('progress');
    bar.max = 1;
    bar.value = 0;
    bar.setAttribute('aria-label', `${stage.replace('_', ' ')} progress`);
    tr.insertCell().append(bar);
    tr.insertCell().className = 'num';
    tr.insertCell().className = 'num';
  }
}

function showProgress(progress) {
  const at = STAGES.indexOf(progress.stage);
  for (const tr of $('stages').tBodies[0].rows) {
    const k = STAGES.indexOf(tr.dataset.stage);
    const bar = tr.querySelector('progress');
    if (k < at) {
      bar.value = 1;
      tr.classList.add('done');
    } else if (k === at) {
      bar.value = progress.fraction;
      tr.classList.toggle('done', progress.fraction >= 1);
      if (progress.iteration !== undefined) tr.cells[2].textContent = String(progress.iteration);
      if (progress.residual !== undefined) tr.cells[3].textContent = progress.residual.toExponential(2);
    }
  }
}

function showJobState(job) {
  $('job-title').textContent = `Job ${job.id}`;
  const status = $('job-status');
  status.textContent = job.status;
  status.className = `status ${job.status}`;
  $('job-elapsed').textContent = elapsedText(job);
  $('job-mesh').textContent = `${job.mesh.file_name ?? 'mesh'}: ${job.mesh.vertices} vertices, ${job.mesh.faces} faces`;
  $('job-cancel').disabled = TERMINAL.has(job.status);
  $('job-delete').disabled = job.status === 'running';
  showVerification(job.verification);
  const error = $('job-error');
  error.hidden = !job.error;
  if (job.error) error.textContent = `${job.error.message} (${job.error.code})`;
  if (job.status === 'succeeded') {
    for (const tr of $('stages').tBodies[0].rows) {
      tr.querySelector('progress').value = 1;
      tr.classList.add('done');
    }
  }
}

function showVerification(verification) {
  const line = $('job-verification');
  line.hidden = !verification;
  if (!verification) return;
  line.className = `verification ${verification.verified ? 'verified' : 'unverified'}`;
  line.textContent = verification.verified
    ? 'Verified: the deployment check found a stable equilibrium within 0.001 of the bbox diagonal of the designed shape.'
    : verification.warning ?? 'NOT VERIFIED: the deployment check did not prove this design.';
}

async function showJob(id) {
  $('view-job').hidden = false;
  $('result').hidden = true;
  $('report').hidden = true;
  $('job-error').hidden = true;
  $('job-verification').hidden = true;
  stageRows();
  const watch = new AbortController();
  jobWatch = watch;
  let job;
  try {
    job = await requestJson(`/v1/jobs/${id}`, { signal: watch.signal });
  } catch (e) {
    if (!watch.signal.aborted) notice(errorText(e));
    return;
  }
  $('job-cancel').onclick = () => cancelJob(job.id);
  $('job-delete').onclick = () => deleteJob(job.id);
  showJobState(job);
  const timer = setInterval(() => $('job-elapsed').textContent = elapsedText(job), 1000);
  watch.signal.addEventListener('abort', () => clearInterval(timer));
  try {
    // The stream replays every event from the start, so the stage table is whole after a reload.
    const done = await followEvents(job.id, {
      signal: watch.signal,
      onEvent(event) {
        if (event.type === 'progress') showProgress(event.data);
        if (event.type === 'status') {
          job = { ...job, status: event.data.status, error: event.data.error };
          if (event.data.status === 'running' && !job.started_at) job.started_at = new Date().toISOString();
          showJobState(job);
        }
      },
    });
    if (!done) return;
    job = done;
  } catch (e) {
    if (watch.signal.aborted) return;
    notice(errorText(e));
    return;
  }
  clearInterval(timer);
  showJobState(job);
  await showOutcome(job, watch.signal);
}

async function cancelJob(id) {
  try {
    showJobState(await requestJson(`/v1/jobs/${id}/cancel`, { method: 'POST' }));
    notice('Cancellation requested.');
  } catch (e) {
    notice(errorText(e));
  }
}

async function deleteJob(id) {
  if (!window.confirm('Delete this job, its input and its artifacts?')) return;
  try {
    await request(`/v1/jobs/${id}`, { method: 'DELETE' });
    notice(`Job ${id} deleted.`);
    location.hash = '#/jobs';
  } catch (e) {
    notice(errorText(e));
  }
}

async function showOutcome(job, signal) {
  const href = (name) => job.artifacts.find((a) => a.name === name)?.href;
  if (job.status === 'failed' && job.error?.report) {
    $('report').hidden = false;
    showReport($('report-body'), job.error.report);
    return;
  }
  if (job.status !== 'succeeded') return;
  try {
    const [glb, linkage, svg, report] = await Promise.all([
      request(href('deployed.glb'), { signal }).then((r) => r.arrayBuffer()),
      requestJson(href('linkage.json'), { signal }),
      request(href('pattern.svg'), { signal }).then((r) => r.text()),
      requestJson(href('report.json'), { signal }),
    ]);
    if (signal.aborted) return;
    $('result').hidden = false;
    $('report').hidden = false;
    showReport($('report-body'), report);
    showDownloads(job);
    deployedView ??= new View3d($('deployed-view'));
    const design = await showDesign(deployedView, glb, linkage);
    wireDesignControls(design);
    const pattern = patternView($('pattern'), svg, (zoom) => {
      $('zoom-level').textContent = `${Math.round(zoom * 100)}%`;
    });
    $('zoom-in').onclick = () => pattern.zoomBy(1.25);
    $('zoom-out').onclick = () => pattern.zoomBy(0.8);
    $('zoom-true').onclick = () => pattern.trueScale();
    $('zoom-fit').onclick = () => pattern.fit();
    for (const box of document.querySelectorAll('[data-layer]')) {
      box.checked = true;
      box.onchange = () => pattern.setLayer(box.dataset.layer, box.checked);
    }
  } catch (e) {
    if (!signal.aborted) notice(`The result could not be shown: ${errorText(e)}`);
  }
}

function wireDesignControls(design) {
  const mode = $('colour-mode');
  const deviation = mode.querySelector('option[value="deviation"]');
  deviation.disabled = !design.hasField('_deviation_mm');
  deviation.textContent = deviation.disabled ? 'simulated deviation (no simulation ran)' : 'simulated deviation';
  if (mode.selectedOptions[0]?.disabled) mode.value = 'triangle_size';
  const recolour = () => showLegend($('deployed-legend'), design.setMode(mode.value));
  mode.onchange = recolour;
  recolour();
  const scrub = $('scrub');
  const play = $('play');
  scrub.value = 1;
  scrub.oninput = () => {
    design.setTime(Number(scrub.value));
    play.textContent = 'Play';
    play.setAttribute('aria-pressed', 'false');
  };
  play.onclick = () => {
    if (design.playing) {
      design.pause();
    } else {
      design.play((fraction) => {
        scrub.value = fraction;
        if (fraction >= 1) {
          play.textContent = 'Play';
          play.setAttribute('aria-pressed', 'false');
        }
      });
    }
    play.textContent = design.playing ? 'Pause' : 'Play';
    play.setAttribute('aria-pressed', String(design.playing));
  };
  $('show-target').onchange = (e) => design.showTarget(e.target.checked);
  $('show-rest').onchange = (e) => design.showRest(e.target.checked);
  design.showTarget($('show-target').checked);
  design.showRest($('show-rest').checked);
}

function showDownloads(job) {
  const list = $('downloads');
  list.replaceChildren();
  for (const a of job.artifacts) {
    const li = document.createElement('li');
    const button = document.createElement('button');
    button.type = 'button';
    button.textContent = `Download ${a.name}`;
    button.onclick = () => download(a.href, a.name).catch((e) => notice(errorText(e)));
    const meta = document.createElement('span');
    meta.className = 'meta';
    meta.textContent = `${a.media_type}, ${a.size_bytes.toLocaleString()} bytes, sha256 ${a.sha256.slice(0, 12)}…`;
    li.append(button, meta);
    list.append(li);
  }
}

// --- start -----------------------------------------------------------------------------

$('sign-in-form').addEventListener('submit', signIn);
$('sign-out').addEventListener('click', signOut);
$('submit-form').addEventListener('submit', submitJob);
$('check').addEventListener('click', checkFeasibility);
$('reset-params').addEventListener('click', () => form?.reset());
$('analysis-colour').addEventListener('change', drawAnalysis);
dropZone($('drop'), $('mesh-file'), chooseFile);
$('jobs-filter').addEventListener('submit', (e) => {
  e.preventDefault();
  listState.tokens = [null];
  listState.index = 0;
  showJobs();
});
$('jobs-status').addEventListener('change', () => $('jobs-filter').requestSubmit());
$('jobs-page-size').addEventListener('change', () => $('jobs-filter').requestSubmit());
$('jobs-next').addEventListener('click', () => {
  listState.index += 1;
  showJobs();
});
$('jobs-first').addEventListener('click', () => {
  listState.index = 0;
  showJobs();
});
window.addEventListener('hashchange', route);
route();
