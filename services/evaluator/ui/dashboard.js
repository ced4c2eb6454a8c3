// The VLM-C4L dashboard: polls the three services' public /v1 endpoints every 2 s and redraws each panel.
// The curator's and trainer's URLs come from the evaluator (config.json); they allow this page's origin (CORS).
"use strict";

import { esc, histogram, lineChart } from "./charts.js";

const POLL_MS = 2000;
const KEY_STORAGE = "c4l-api-key";
const SPLITS = ["train", "val", "test"];
// the report's colours (c4l.demo.examples): ground truth magenta, predictions per DriveSynth category
const GT_COLOUR = "#ff00ff";
const CLASS_COLOURS = { vehicle: "#ff5050", pedestrian: "#50ff50", cyclist: "#50a0ff" };
const OTHER_COLOUR = "#ffff00";
const EXAMPLE_SCORE = 0.3;
const EXAMPLES = 4;

const state = {
  urls: { evaluator: "" },
  key: sessionStorage.getItem(KEY_STORAGE) || "",
  chosen: { dataset: null, job: null, model: null, exampleDataset: null },
  pinned: {},               // fields the user chose in a select: polling no longer moves them
  lossTrace: new Map(),     // job id -> [[step, loss]] seen while polling
  coco: new Map(),          // "dataset:split" -> COCO export (dataset versions are immutable)
  proposals: new Map(),     // proposal id -> σ values (a finished proposal never changes)
  images: new Map(),        // image id -> object URL of its bytes
  predictions: new Map(),   // "model:image" -> detections
  busy: false,
  examplesBusy: false,
};

class ApiError extends Error {
  constructor(status, detail, service, path) {
    super(status ? `${service} ${path}: HTTP ${status}: ${detail}` : detail);
    Object.assign(this, { status, detail, service, path });
  }
}

async function api(service, path, options = {}) {
  const headers = { ...(options.headers || {}) };
  if (state.key) headers["X-API-Key"] = state.key;
  let response;
  try {
    response = await fetch(`${state.urls[service]}${path}`, { ...options, headers });
  } catch (error) {
    throw new ApiError(0, `${service} at ${state.urls[service] || location.origin} is unreachable`, service, path);
  }
  if (!response.ok) {
    let detail = response.statusText;
    try { detail = (await response.json()).detail || detail; } catch (_) { /* not JSON */ }
    if (response.status === 401) showKeyProblem(`The API key was refused by the ${service} (401: ${detail}): enter a valid key above.`);
    throw new ApiError(response.status, detail, service, path);
  }
  const type = response.headers.get("content-type") || "";
  return type.startsWith("application/json") ? response.json() : response.blob();
}

const $ = (id) => document.getElementById(id);
const pct = (v) => (v === null || v === undefined ? "—" : (100 * v).toFixed(1));
const num = (v, digits = 3) => (v === null || v === undefined || !Number.isFinite(v) ? "—" : v.toFixed(digits));

function showKeyProblem(message) {
  const banner = $("key-message");
  banner.textContent = message;
  banner.className = message ? "banner error" : "banner";
}

function setPanel(id, html) {
  const body = document.querySelector(`#${id} .body`);
  if (body.dataset.html !== html) { body.innerHTML = html; body.dataset.html = html; }
  document.querySelector(`#${id} .error`).textContent = "";
}

function panelError(id, error) {
  document.querySelector(`#${id} .error`).textContent = String(error.message || error);
}

function bar(done, total) {
  if (!total) return done ? `${done}` : "";
  const share = Math.max(0, Math.min(1, done / total));
  return `<span class="bar"><span style="width:${(100 * share).toFixed(0)}%"></span></span> ${done}/${total}`;
}

function options(items, chosen, label) {
  return items.map((item) => `<option value="${item.id}" ${item.id === chosen ? "selected" : ""}>${esc(label(item))}</option>`).join("");
}

// --- batches --------------------------------------------------------------------------------------------
async function batches() {
  const list = await api("curator", "/v1/batches?limit=20");
  const details = await Promise.all(list.slice(0, 10).map((b) => api("curator", `/v1/batches/${b.id}`)));
  const rows = details.map((b) => {
    const p = b.progress || {};
    const rejected = b.rejections.map((r) => `<li>${esc(r.file_name)}: ${esc(r.reason)}</li>`).join("");
    return `<tr data-batch-id="${b.id}" data-status="${b.status}" data-accepted="${b.counts.accepted}" data-rejected="${b.counts.rejected}">` +
      `<td>${b.id}</td><td>${esc(b.name || "")}</td><td class="status ${b.status}">${b.status}</td>` +
      `<td>${bar(p.step || 0, p.total_steps)} ${esc(p.stage || "")}</td><td>${b.counts.accepted}</td>` +
      `<td>${b.counts.rejected}${rejected ? `<details><summary>why</summary><ul>${rejected}</ul></details>` : ""}</td>` +
      `<td class="small vlm" title="${esc(b.vlm_id || "")}">${esc(b.vlm_id || "")}</td>` +
      `<td class="small">${b.error ? `<span class="error">${esc(b.error)}</span>` : ""}</td></tr>`;
  });
  setPanel("batches", rows.length
    ? `<table><tr><th>id</th><th>name</th><th>status</th><th>scoring</th><th>accepted</th><th>rejected</th><th>VLM</th><th></th></tr>${rows.join("")}</table>`
    : "<p>No batches yet: <code>c4l upload DIR</code>.</p>");
}

// --- datasets -------------------------------------------------------------------------------------------
async function splitConfidences(datasetId) {
  const groups = {};
  for (const split of SPLITS) {
    const key = `${datasetId}:${split}`;
    if (!state.coco.has(key)) state.coco.set(key, await api("curator", `/v1/datasets/${datasetId}/coco?split=${split}`));
    groups[split] = state.coco.get(key).images.map((i) => i.c4l_confidence).filter((c) => c !== null && c !== undefined);
  }
  return groups;
}

async function datasets() {
  const list = await api("curator", "/v1/datasets?limit=50");
  if (!list.length) { setPanel("datasets", "<p>No dataset versions yet.</p>"); return; }
  if (!list.some((d) => d.id === state.chosen.dataset)) {
    state.chosen.dataset = (list.find((d) => d.kind === "extracted") || list[0]).id;
  }
  const rows = list.map((d) => `<tr data-dataset-id="${d.id}" data-train="${d.counts.train}" data-val="${d.counts.val}" data-test="${d.counts.test}">` +
    `<td>${d.id}</td><td>${esc(d.name || "")}</td><td>${esc(d.scenario || d.kind)}</td><td>${d.partition}</td>` +
    `<td>${d.counts.train}</td><td>${d.counts.val}</td><td>${d.counts.test}</td><td>${num(d.threshold, 2)}</td></tr>`);
  const detail = await api("curator", `/v1/datasets/${state.chosen.dataset}`);
  const ks = (detail.statistics && detail.statistics.ks) || {};
  const ksRows = Object.entries(ks).map(([pair, v]) =>
    `<tr><td>${pair}</td><td data-ks-pair="${pair}">${num(v.statistic)}</td><td>${num(v.pvalue, 2)}</td></tr>`).join("");
  const chart = detail.statistics
    ? histogram(await splitConfidences(detail.id), { title: `dataset ${detail.id}: CLIP confidence per split`, xLabel: "C" })
    : `<p>dataset ${detail.id} is a routine set: no confidences.</p>`;
  setPanel("datasets",
    `<table><tr><th>id</th><th>name</th><th>scenario</th><th>partition</th><th>train</th><th>val</th><th>test</th><th>threshold</th></tr>${rows.join("")}</table>` +
    `<label>dataset <select id="dataset-choice">${options(list, state.chosen.dataset, (d) => `${d.id} ${d.name || d.scenario || d.kind}`)}</select></label>` +
    `<div class="row">${chart}${ksRows ? `<table class="ks"><tr><th>splits</th><th>KS</th><th>p</th></tr>${ksRows}</table>` : ""}` +
    `${severityTable(detail.severity_statistics)}</div>`);
}

// how strongly the corner case shows per split (the images' "severity" attribute: fog β, glare lift)
function severityTable(stats) {
  if (!stats) return "";
  const splits = SPLITS.map((s) => {
    const row = stats.splits[s] || {};
    return `<tr data-severity-split="${s}" data-count="${row.count ?? 0}"><td>${s}</td><td>${row.count ?? 0}</td>` +
      `<td>${num(row.mean)}</td><td>${num(row.median)}</td></tr>`;
  }).join("");
  const ks = Object.entries(stats.ks).map(([pair, v]) =>
    `<tr><td>${pair}</td><td data-severity-ks-pair="${pair}">${num(v.statistic)}</td><td>${num(v.pvalue, 2)}</td></tr>`).join("");
  return `<div class="severity"><table><tr><th>split</th><th>n</th><th>mean severity</th><th>median</th></tr>${splits}</table>` +
    `<table><tr><th>splits</th><th>KS on severity</th><th>p</th></tr>${ks}</table></div>`;
}

// --- jobs -----------------------------------------------------------------------------------------------
async function jobs() {
  const list = await api("trainer", "/v1/jobs?limit=20");
  if (!list.length) { setPanel("jobs", "<p>No training jobs yet.</p>"); return; }
  const live = list.find((j) => j.status === "running" || j.status === "queued");
  // follow the live job unless the user picked one
  if (!list.some((j) => j.id === state.chosen.job) || (!state.pinned.job && live)) state.chosen.job = (live || list[0]).id;
  for (const job of list) {
    const p = job.progress || {};
    if (Number.isFinite(p.step) && Number.isFinite(p.loss)) {
      const trace = state.lossTrace.get(job.id) || [];
      if (!trace.length || trace[trace.length - 1][0] !== p.step) trace.push([p.step, p.loss]);
      state.lossTrace.set(job.id, trace);
    }
  }
  const rows = list.map((j) => {
    const p = j.progress || {};
    const cancellable = j.status === "queued" || j.status === "running";
    return `<tr data-job-id="${j.id}" data-status="${j.status}" data-step="${p.step ?? ""}">` +
      `<td>${j.id}</td><td>${j.kind}</td><td class="status ${j.status}">${j.status}</td>` +
      `<td>${bar(p.step || 0, p.total_steps)}</td><td>${p.epoch ?? "—"}/${p.epochs ?? "—"}</td><td>${num(p.loss)}</td>` +
      `<td>${j.result && j.result.model_id ? j.result.model_id : ""}</td>` +
      `<td>${cancellable ? `<button class="cancel" data-job-id="${j.id}">cancel</button>` : ""}</td></tr>`;
  });
  const job = list.find((j) => j.id === state.chosen.job);
  const history = (job.progress && job.progress.epoch_history) || [];
  const curves = lineChart([{ name: "loss (live, per step)", points: state.lossTrace.get(job.id) || [] }],
    { title: `job ${job.id}: training loss`, xLabel: "step", yLabel: "loss" }) +
    lineChart([{ name: "epoch loss", points: history.map((h) => [h.epoch, h.loss]) },
               { name: "val AP ×100", points: history.filter((h) => h.val_ap !== null).map((h) => [h.epoch, 100 * h.val_ap]) }],
    { title: `job ${job.id}: per epoch`, xLabel: "epoch", yLabel: "" });
  setPanel("jobs",
    `<table><tr><th>id</th><th>kind</th><th>status</th><th>progress</th><th>epoch</th><th>loss</th><th>model</th><th></th></tr>${rows.join("")}</table>` +
    `<label>job <select id="job-choice">${options(list, state.chosen.job, (j) => `${j.id} ${j.kind} ${j.status}`)}</select></label>` +
    `<div class="row">${curves}</div>`);
}

async function cancelJob(jobId) {
  const message = $("jobs-message");
  try {
    await api("trainer", `/v1/jobs/${jobId}/cancel`, { method: "POST" });
    message.textContent = `cancel asked for job ${jobId}`;
    message.className = "note";
  } catch (error) {
    message.textContent = `cancel of job ${jobId} failed: ${error.message}`;
    message.className = "error";
  }
  refresh();
}

// --- rounds ---------------------------------------------------------------------------------------------
const STAGES = ["extract", "train", "evaluate", "propose", "accept", "done"];

async function rounds() {
  const list = await api("evaluator", "/v1/rounds?limit=20");
  const rows = list.map((r) => `<tr data-round-id="${r.id}" data-stage="${r.stage}" data-status="${r.status}">` +
    `<td>${r.id}</td><td>${esc(r.scenario)}</td><td>${STAGES.map((s) => `<span class="stage ${s === r.stage ? "now" : ""}">${s}</span>`).join("")}</td>` +
    `<td class="status ${r.status}">${r.status}</td><td>${r.outputs.dataset_id ?? ""}</td><td>${r.outputs.model_id ?? ""}</td>` +
    `<td class="small">${esc(r.error || "")}</td></tr>`);
  setPanel("rounds", rows.length
    ? `<table><tr><th>id</th><th>scenario</th><th>stage</th><th>status</th><th>dataset</th><th>model</th><th></th></tr>${rows.join("")}</table>`
    : "<p>No rounds yet: <code>c4l round start ...</code>.</p>");
}

// --- severity terciles ---------------------------------------------------------------------------------
const TERCILES = ["low", "mid", "high"];

async function terciles() {
  const list = (await api("evaluator", "/v1/evaluations?limit=50"))
    .filter((e) => e.stratify && e.status === "succeeded").slice(0, 6);
  const rows = list.flatMap((e) => e.results.filter((r) => r.terciles).map((r) =>
    `<tr data-evaluation-id="${e.id}" data-target="${esc(r.target)}"><td>${e.id}</td><td>${e.model_id}</td>` +
    `<td>${esc(r.label || r.target)}</td><td>${esc(e.stratify.by)}</td>` +
    TERCILES.map((t) => {
      const cell = r.terciles[t] || {};
      const ap = cell.ap === undefined || cell.ap === null || cell.ap < 0 ? null : cell.ap;  // -1: COCO's undefined
      const range = cell.severity ? `${num(cell.severity[0])}–${num(cell.severity[1])}` : "—";
      return `<td data-tercile="${t}" data-ap="${ap ?? ""}" data-images="${cell.n_images ?? 0}">${pct(ap)}` +
        `<span class="small"> n=${cell.n_images ?? 0}, ${range}</span></td>`;
    }).join("") + "</tr>"));
  setPanel("terciles", rows.length
    ? `<p>AP ×100 per severity tercile (low = mildest; n images and the severity range of each tercile).</p>` +
      `<table><tr><th>evaluation</th><th>model</th><th>test set</th><th>by</th>${TERCILES.map((t) => `<th>${t}</th>`).join("")}</tr>${rows.join("")}</table>`
    : "<p>No stratified evaluation yet: <code>c4l evaluations create --model M --target D:test --stratify severity</code>.</p>");
}

// --- forgetting matrix ----------------------------------------------------------------------------------
function heat(value, max) {
  if (value === null || value === undefined) return "#eee";
  const t = max > 0 ? value / max : 0;
  return `hsl(${(210 - 170 * t).toFixed(0)}, 70%, ${(92 - 45 * t).toFixed(0)}%)`;
}

async function matrix(models) {
  if (!models.length) { setPanel("matrix", "<p>No models yet.</p>"); return; }
  const latest = models[0].id;
  const status = await api("evaluator", `/v1/scenarios/status?model_id=${latest}`);
  const max = Math.max(0, ...status.matrix.flat().filter((v) => v !== null));
  const head = status.columns.map((c) => `<th>${esc(c.label || c.target)}</th>`).join("");
  const rows = status.rows.map((row, i) => `<tr><th>${esc(row.name || `model ${row.model_id}`)}</th>` +
    status.matrix[i].map((v, j) => `<td data-row="${i}" data-col="${j}" data-value="${v ?? ""}" style="background:${heat(v, max)}">${pct(v)}</td>`).join("") + "</tr>");
  const bwt = status.backward_transfer;
  const states = status.scenarios.map((s) => `<span class="tag">${esc(s.scenario)}: ${s.resolved ? "resolved" : "open"}${s.regressed ? ", regressed" : ""}</span>`).join(" ");
  setPanel("matrix", `<p>AP ×100 along model ${latest}'s lineage (rows: model after each round; columns: test sets).</p>` +
    `<table class="heatmap" data-model-id="${latest}"><tr><th></th>${head}</tr>${rows.join("")}</table>` +
    `<p>Backward transfer: <b id="bwt" data-value="${bwt ?? ""}">${bwt === null ? "—" : (100 * bwt).toFixed(1)}</b> AP. ${states}</p>`);
}

// --- core sets ------------------------------------------------------------------------------------------
async function sigmas(proposalId) {
  if (!state.proposals.has(proposalId)) {
    const proposal = await api("evaluator", `/v1/core-proposals/${proposalId}`);
    if (proposal.status !== "succeeded") return { values: proposal.items.map((i) => i.sigma), tau: proposal.tau };
    state.proposals.set(proposalId, { values: proposal.items.map((i) => i.sigma), tau: proposal.tau });
  }
  return state.proposals.get(proposalId);
}

async function coreSets() {
  const list = await api("evaluator", "/v1/core-sets?limit=20");
  if (!list.length) { setPanel("coresets", "<p>No core sets yet.</p>"); return; }
  const rows = list.flatMap((c) => c.versions.map((v) => {
    const p = v.provenance || {};
    const what = p.kind === "accept"
      ? `proposal ${p.proposal_id ?? "—"} (τ ${p.tau ?? "—"}, job ${p.job_id ?? "—"}): +${(p.added || []).length}, −${(p.evicted || []).length}`
      : `${esc(p.kind || p.strategy || "initial")} ${esc(p.strategy || "")} from dataset ${p.dataset_id ?? "—"}`;
    return `<tr data-core-set-id="${c.id}" data-version="${v.version}" data-members="${v.n_members}">` +
      `<td>${c.id} ${esc(c.name)}</td><td>v${v.version}</td><td>${v.n_members}</td>` +
      `<td class="small">${Object.entries(v.scenarios).map(([s, n]) => `${esc(s)} ${n}`).join(", ")}</td><td class="small">${what}</td></tr>`;
  }));
  const accepted = list.flatMap((c) => c.versions).filter((v) => v.provenance && v.provenance.proposal_id);
  let chart = "<p>No proposal accepted yet: no σ to show.</p>";
  if (accepted.length) {
    const last = accepted[accepted.length - 1];
    const { values, tau } = await sigmas(last.provenance.proposal_id);
    chart = histogram({ "σ": values }, { title: `σ of proposal ${last.provenance.proposal_id}`, xLabel: "σ", vline: tau, vlineLabel: `τ = ${tau}` });
  }
  setPanel("coresets", `<table><tr><th>core set</th><th>version</th><th>members</th><th>per scenario</th><th>provenance</th></tr>${rows.join("")}</table>${chart}`);
}

// --- examples -------------------------------------------------------------------------------------------
async function imageUrl(imageId) {
  if (!state.images.has(imageId)) {
    state.images.set(imageId, URL.createObjectURL(await api("curator", `/v1/images/${imageId}/content`)));
  }
  return state.images.get(imageId);
}

function boxes(list, colourOf, cls) {
  return list.map((b) => `<rect class="${cls}" x="${b.bbox[0]}" y="${b.bbox[1]}" width="${b.bbox[2]}" height="${b.bbox[3]}" stroke="${colourOf(b)}"/>`).join("");
}

async function examples(models, datasetList) {
  if (!models.length || !datasetList.length) { setPanel("examples", "<p>Needs a model and a dataset.</p>"); return; }
  if (!models.some((m) => m.id === state.chosen.model)) state.chosen.model = models[0].id;
  if (!datasetList.some((d) => d.id === state.chosen.exampleDataset)) state.chosen.exampleDataset = datasetList[0].id;
  const key = `${state.chosen.exampleDataset}:test`;
  if (!state.coco.has(key)) state.coco.set(key, await api("curator", `/v1/datasets/${state.chosen.exampleDataset}/coco?split=test`));
  const coco = state.coco.get(key);
  const names = Object.fromEntries(coco.categories.map((c) => [c.id, c.name]));
  const cards = [];
  for (const image of coco.images.slice(0, EXAMPLES)) {
    const predKey = `${state.chosen.model}:${image.id}`;
    if (!state.predictions.has(predKey)) {
      state.predictions.set(predKey, (await api("evaluator", `/v1/models/${state.chosen.model}/predictions?image_id=${image.id}&min_score=${EXAMPLE_SCORE}`)).detections);
    }
    const predicted = state.predictions.get(predKey);
    const truth = coco.annotations.filter((a) => a.image_id === image.id).map((a) => ({ ...a, category: names[a.category_id] }));
    cards.push(`<div class="example" data-image-id="${image.id}" data-gt="${truth.length}" data-pred="${predicted.length}">` +
      `<div class="frame"><img src="${await imageUrl(image.id)}" width="${image.width * 2}" height="${image.height * 2}">` +
      `<svg viewBox="0 0 ${image.width} ${image.height}" width="${image.width * 2}" height="${image.height * 2}">` +
      boxes(truth, () => GT_COLOUR, "gt") + boxes(predicted, (b) => CLASS_COLOURS[b.category] || OTHER_COLOUR, "pred") + "</svg></div>" +
      `<div class="small">image ${image.id}: ${truth.length} true, ${predicted.length} predicted</div></div>`);
  }
  const legend = `<div class="legend"><span><i class="gt-key"></i>ground truth</span>` +
    Object.entries(CLASS_COLOURS).map(([name, colour]) => `<span><i style="border-color:${colour}"></i>predicted ${name}</span>`).join("") +
    `<span>(score ≥ ${EXAMPLE_SCORE})</span></div>`;
  setPanel("examples",
    `<label>model <select id="model-choice">${options(models, state.chosen.model, (m) => `${m.id} ${m.name || ""}`)}</select></label> ` +
    `<label>test split of <select id="example-dataset-choice">${options(datasetList, state.chosen.exampleDataset, (d) => `${d.id} ${d.name || d.scenario || d.kind}`)}</select></label>` +
    legend + `<div class="row">${cards.join("")}</div>`);
}

// --- the poll loop --------------------------------------------------------------------------------------
async function guarded(id, work) {
  try { await work(); } catch (error) { panelError(id, error); }
}

async function checkKey() {
  const access = await api("evaluator", "/v1/access");
  if (access.key === "refused") showKeyProblem("The API key was refused: cancelling, images and predictions will fail; enter a valid key above.");
  else if (access.key === "missing") showKeyProblem("This suite needs an API key (C4L_API_KEYS is set): enter one above to cancel jobs and see predictions.");
  else showKeyProblem("");
  $("key-state").textContent = access.keys_required ? `key ${access.key}` : "no key needed (loopback only)";
}

async function refresh() {
  if (state.busy) return;
  state.busy = true;
  try {
    await guarded("key", checkKey);
    const [models, datasetList] = await Promise.all([
      api("trainer", "/v1/models?limit=50").catch(() => []), api("curator", "/v1/datasets?limit=50").catch(() => []),
    ]);
    // examples may wait seconds on a first prediction: they never hold back the other panels' polls
    if (!state.examplesBusy) {
      state.examplesBusy = true;
      guarded("examples", () => examples(models, datasetList)).finally(() => { state.examplesBusy = false; });
    }
    await Promise.all([
      guarded("batches", batches), guarded("datasets", datasets), guarded("jobs", jobs), guarded("rounds", rounds),
      guarded("matrix", () => matrix(models)), guarded("terciles", terciles), guarded("coresets", coreSets),
    ]);
    $("updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
    $("updated").dataset.polls = String(Number($("updated").dataset.polls || 0) + 1);
  } finally {
    state.busy = false;
  }
}

function choose(field, id) {
  state.chosen[field] = Number(id);
  state.pinned[field] = true;
  refresh();
}

async function start() {
  const config = await (await fetch("config.json")).json();
  state.urls = { curator: config.curator_url, trainer: config.trainer_url, evaluator: "" };
  $("links").innerHTML = Object.entries({ curator: config.curator_url, trainer: config.trainer_url, evaluator: location.origin })
    .map(([name, url]) => `<a href="${url}/docs">${name} API</a>`).join(" · ");
  $("api-key").value = state.key;
  $("key-form").addEventListener("submit", (event) => {
    event.preventDefault();
    state.key = $("api-key").value.trim();
    if (state.key) sessionStorage.setItem(KEY_STORAGE, state.key); else sessionStorage.removeItem(KEY_STORAGE);
    state.predictions.clear();
    guarded("key", checkKey);  // at once, even while a poll is still in flight
    refresh();
  });
  document.body.addEventListener("click", (event) => {
    const button = event.target.closest("button.cancel");
    if (button) cancelJob(Number(button.dataset.jobId));
  });
  document.body.addEventListener("change", (event) => {
    const fields = { "dataset-choice": "dataset", "job-choice": "job", "model-choice": "model", "example-dataset-choice": "exampleDataset" };
    if (fields[event.target.id]) choose(fields[event.target.id], event.target.value);
  });
  await refresh();
  setInterval(refresh, POLL_MS);
}

start();
