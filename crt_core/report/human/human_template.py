"""The single-file page of :mod:`crt_core.report.human.human_pages`: HTML, CSS and JavaScript, no external resource.

``__TITLE__`` and ``__STUDY_JSON__`` are replaced by :func:`crt_core.report.human.human_pages.page_html`. The study JSON
holds ``id``, ``kind`` ("mos" | "errors"), ``seed``, ``seconds_per_item`` (the time estimate), ``items`` [{row,
item, image, sentence, references?}], ``practice`` ({image, sentence, references?} or null: one item shown first,
answered like the others and never exported or scored) and ``scale`` [{value, label, hint}] (MOS) or
``categories`` (errors). Answers live in the browser's localStorage under ``crt-human/<study id>/<rater>``; the
order of the items is a seeded shuffle of (study seed, rater id).
"""

PAGE_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>
  * { box-sizing: border-box; }
  html, body { margin: 0; height: 100%; font-family: system-ui, "DejaVu Sans", Arial, sans-serif; color: #1c2430;
               background: #f4f6f8; }
  header { height: 46px; display: flex; align-items: center; gap: 14px; padding: 0 14px; background: #263238;
           color: #eceff1; font-size: 15px; }
  header .grow { flex: 1; }
  header button { font-size: 14px; }
  #progress { font-weight: 600; font-variant-numeric: tabular-nums; }
  button { font: inherit; padding: 6px 12px; border-radius: 6px; border: 1px solid #90a4ae; background: #fff;
           cursor: pointer; }
  button:hover { background: #e3f2fd; }
  button.primary { background: #1565c0; border-color: #0d47a1; color: #fff; }
  #start { max-width: 900px; margin: 24px auto; background: #fff; padding: 18px 26px; border-radius: 10px;
           box-shadow: 0 1px 4px rgba(0,0,0,.15); line-height: 1.45; }
  #start input { font: inherit; padding: 6px 8px; width: 16em; }
  #start .error { color: #c62828; }
  main { display: grid; grid-template-columns: minmax(0, 1fr) 450px; gap: 14px; padding: 10px 14px;
         height: calc(100vh - 46px); }
  figure { margin: 0; display: flex; align-items: flex-start; justify-content: center; min-height: 0; }
  figure { height: calc(100vh - 66px); }
  figure img { width: 100%; height: 100%; object-fit: contain; object-position: center top; }
  #panel { display: flex; flex-direction: column; gap: 10px; min-height: 0; overflow-y: auto; }
  #panel:focus { outline: none; }   /* it takes the focus after a click only so that no button keeps it */
  .legend { font-size: 13px; color: #455a64; }
  .swatch { display: inline-block; width: 14px; height: 10px; border: 2px solid; vertical-align: middle; }
  .sentence { font-size: 21px; line-height: 1.35; background: #fff; padding: 12px 14px; border-radius: 8px;
              border-left: 5px solid #1565c0; margin: 0; }
  .question { font-weight: 600; margin: 4px 0 0; }
  .choices { display: flex; flex-direction: column; gap: 5px; }
  .choice { display: flex; align-items: center; gap: 10px; text-align: left; padding: 6px 10px; }
  .choice .k { display: inline-block; min-width: 26px; text-align: center; font-weight: 700; border-radius: 4px;
               background: #eceff1; padding: 1px 4px; }
  .choice small { display: block; color: #546e7a; font-size: 12px; }
  .choice.on { background: #1565c0; color: #fff; border-color: #0d47a1; }
  .choice.on small { color: #e3f2fd; }
  .choice.on .k { background: #0d47a1; }
  .nav { display: flex; gap: 8px; align-items: center; }
  .hint { font-size: 12px; color: #607d8b; }
  details.refs { font-size: 13px; color: #37474f; }
  #notice { font-size: 13px; color: #2e7d32; min-height: 1em; }
  #practice-banner { background: #fff8e1; border: 1px solid #ffb300; border-radius: 6px; padding: 6px 10px;
                     font-size: 14px; }
  .hidden { display: none !important; }
  /* narrow screens (phones, or a desktop at 200% zoom): the scene above the text, never narrower than the screen */
  @media (max-width: 900px) {
    header { height: auto; min-height: 46px; flex-wrap: wrap; gap: 8px; padding: 6px 10px; }
    main { grid-template-columns: minmax(0, 1fr); height: auto; padding: 8px; }
    figure { height: auto; }
    figure img { height: auto; max-height: 70vh; }
    #panel { overflow-y: visible; }
  }
</style>
</head>
<body>
<header>
  <strong>__TITLE__</strong>
  <span id="who"></span>
  <span class="grow"></span>
  <span id="progress" role="status" aria-live="polite"></span>
  <button id="change" class="hidden" title="Start as another rater">Change rater</button>
  <button id="export" class="hidden primary" title="Save your answers as a CSV file">Export CSV</button>
</header>

<section id="start">
  <h2 style="margin-top:0">__TITLE__</h2>
  <div id="instructions"></div>
  <p><label>Your rater id (letters, digits, - or _):
     <input id="rater" autocomplete="off" maxlength="40"></label>
     <button id="begin" class="primary">Start</button> <span id="start-error" class="error"></span></p>
  <p class="hint">Your answers are kept in this browser as you go: you can close the page and come back.
     When you are done, press <b>Export CSV</b> and send the file to the study's organiser.</p>
</section>

<main id="work" class="hidden">
  <figure><img id="scene" alt="A top view of a table with four bins and everyday objects; the target object is outlined in light blue, the destination bin in red"></figure>
  <section id="panel" tabindex="-1" aria-label="the instruction to judge">
    <div class="legend"><span class="swatch" style="border-color:#4fc3f7"></span> target object
      &nbsp; <span class="swatch" style="border-color:#e53935"></span> destination</div>
    <div id="practice-banner" class="hidden"><b>Practice item: not scored.</b> Try the keys on it; the study's
      items follow.</div>
    <p class="sentence" id="sentence"></p>
    <details class="refs hidden" id="refs"><summary>Human reference instructions</summary><ul id="reflist"></ul></details>
    <p class="question" id="question"></p>
    <div class="choices" id="choices"></div>
    <div class="nav"><button id="prev">&larr; Previous</button><button id="next">Next &rarr;</button>
      <button id="gap" class="hidden" title="Go to the first item you have not answered yet">Next unanswered</button>
      <span class="grow"></span></div>
    <div class="hint" id="keys"></div>
    <div id="notice" aria-live="polite"></div>
  </section>
</main>

<script type="application/json" id="study">__STUDY_JSON__</script>
<script>
"use strict";
const S = JSON.parse(document.getElementById("study").textContent);
const MOS = S.kind === "mos";
const $ = (id) => document.getElementById(id);
const PREFIX = "crt-human/" + S.id + "/";
let rater = null, order = [], pos = 0, answers = {};
let practicing = false, practiced = false, practiceAnswer = undefined, message = "";

// ---- seeded per-rater order: FNV-1a hash of "seed:rater" seeds mulberry32, then Fisher-Yates
function hash32(text) { let h = 0x811c9dc5; for (let i = 0; i < text.length; i++) { h ^= text.charCodeAt(i);
  h = Math.imul(h, 0x01000193) >>> 0; } return h >>> 0; }
function mulberry32(a) { return function () { a = (a + 0x6D2B79F5) >>> 0; let t = a;
  t = Math.imul(t ^ (t >>> 15), t | 1); t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
  return ((t ^ (t >>> 14)) >>> 0) / 4294967296; }; }
function raterOrder(r) { const idx = S.items.map((_, i) => i); const rand = mulberry32(hash32(S.seed + ":" + r));
  for (let i = idx.length - 1; i > 0; i--) { const j = Math.floor(rand() * (i + 1)); [idx[i], idx[j]] = [idx[j], idx[i]]; }
  return idx; }

// ---- storage
function save() { localStorage.setItem(PREFIX + rater, JSON.stringify({answers: answers, pos: pos, practiced: practiced}));
  localStorage.setItem(PREFIX + "last-rater", rater); }
function load(r) { try { return JSON.parse(localStorage.getItem(PREFIX + r)) || {}; } catch (e) { return {}; } }

// ---- instructions
function instructionsHtml() {
  if (MOS) {
    return "<p>Each screen shows a scene photographed from above. The <b>target object</b> is in the <b style='color:#0288d1'>light blue</b> box " +
      "and the <b>destination</b> is the <b style='color:#c62828'>red</b> box. Beside the scene (below it on a narrow screen) is an instruction asking a robot to move the target to the destination.</p>" +
      "<p>Rate the <b>intelligibility</b> of the instruction: how clear and understandable it is to read.</p><ul>" +
      S.scale.map(s => "<li><b>" + s.value + " " + s.label + "</b>" + (s.hint ? ": " + s.hint : "") + "</li>").join("") + "</ul>" +
      "<p>Keys: <b>1</b>-<b>5</b> rate and go to the next sentence; <b>&larr;</b> / <b>&rarr;</b> move back and forth. " + S.items.length +
      " sentences in all: about " + minutes() + " minutes at roughly " + (S.seconds_per_item || 10) + " seconds a sentence." + practiceLine() + "</p>";
  }
  return "<p>Each screen shows a scene (target object in the <b style='color:#0288d1'>light blue</b> box, destination in the <b style='color:#c62828'>red</b> box) " +
    "and a generated instruction. Mark the error(s) it makes, each by its main cause, or mark it as having none:</p><ul>" +
    S.categories.map(c => "<li><b>" + c.code + "</b> " + c.name + ": " + c.definition + "</li>").join("") + "</ul>" +
    "<p>Keys: <b>1</b>-<b>5</b> toggle " + S.categories.map(c => c.code).join(" / ") + "; <b>0</b> no error; <b>&rarr;</b> or Enter next, <b>&larr;</b> previous. " +
    S.items.length + " sentences in all: about " + minutes() + " minutes at roughly " + (S.seconds_per_item || 10) + " seconds a sentence." + practiceLine() + "</p>";
}
function practiceLine() { return S.practice ? " First comes one <b>practice item</b>, which is not scored." : ""; }
function minutes() { return Math.max(1, Math.round(S.items.length * (S.seconds_per_item || 10) / 60)); }

// ---- answers
function isDone(v) { return MOS ? (v >= 1 && v <= 5) : (v !== undefined && (v.none || v.cats.length > 0)); }
function nDone() { return S.items.filter(it => isDone(answers[it.row])).length; }
function current() { return practicing ? S.practice : S.items[order[pos]]; }

function choicesHtml() {
  if (MOS) return S.scale.map(s => "<button class='choice' data-v='" + s.value + "'><span class='k'>" + s.value + "</span>" + s.label + "</button>").join("");
  return S.categories.map((c, i) => "<button class='choice' data-v='" + c.code + "' title='" + c.definition.replace(/'/g, "&#39;") + "'><span class='k'>" + (i + 1) +
    "</span><span><b>" + c.code + "</b> " + c.name + "<small>" + c.definition + "</small></span></button>").join("") +
    "<button class='choice' data-v='none'><span class='k'>0</span><span><b>No error</b></span></button>";
}

function render() {
  const it = current();
  $("scene").src = it.image;
  $("sentence").textContent = it.sentence;
  $("work").dataset.row = practicing ? "practice" : it.row;
  $("practice-banner").classList.toggle("hidden", !practicing);
  $("progress").textContent = practicing ? "practice item (not scored) · then " + S.items.length + " items" :
    "item " + (pos + 1) + " of " + S.items.length + " · " + nDone() + " answered";
  const v = practicing ? practiceAnswer : answers[it.row];
  document.querySelectorAll(".choice").forEach(b => {
    const d = b.dataset.v;
    const on = MOS ? (String(v) === d) : (v !== undefined && (d === "none" ? v.none : v.cats.indexOf(d) >= 0));
    b.classList.toggle("on", !!on);
    b.setAttribute("aria-pressed", on ? "true" : "false");
  });
  const left = unanswered();
  $("gap").classList.toggle("hidden", left.length === 0 || practicing);
  if (!MOS) { const refs = it.references || []; $("refs").classList.toggle("hidden", refs.length === 0);
    $("reflist").innerHTML = ""; refs.forEach(r => { const li = document.createElement("li"); li.textContent = r; $("reflist").appendChild(li); }); }
  if (practicing) { $("notice").textContent = MOS ? "Rate this practice sentence to go on to the study." :
    "Mark this practice sentence, then press Next (or Enter) to go on to the study."; return; }
  if (message) { $("notice").textContent = message; message = ""; return; }
  $("notice").textContent = left.length === 0 ? "All " + S.items.length + " answered: press Export CSV." :
    nDone() + " of " + S.items.length + " answered; not yet: item" + (left.length > 1 ? "s " : " ") +
    left.slice(0, 10).map(i => i + 1).join(", ") + (left.length > 10 ? " …" : "") + " (press Next unanswered).";
}

// positions (in this rater's order) of the items without an answer
function unanswered() { return order.map((k, i) => i).filter(i => !isDone(answers[S.items[order[i]].row])); }
function goToGap() { const left = unanswered(); if (left.length) { pos = left.find(i => i > pos) ?? left[0]; save(); render(); } }
// after a click the focus leaves the button, so a later Space or Enter cannot press it on an item not yet seen
function settle() { $("panel").focus({preventScroll: true}); }

function endPractice() { practicing = false; practiced = true; message = "Practice done (not scored): item 1 of " +
  S.items.length + " follows."; save(); render(); }
function go(delta) { if (practicing) { if (delta > 0) endPractice(); return; }
  pos = Math.max(0, Math.min(S.items.length - 1, pos + delta)); save(); render(); }

function answer(d) {
  if (practicing) {
    if (MOS) { practiceAnswer = Number(d); endPractice(); return; }
    let v = practiceAnswer || {cats: [], none: false};
    if (d === "none") v = {cats: [], none: !v.none};
    else v = {cats: v.cats.indexOf(d) >= 0 ? v.cats.filter(c => c !== d) : v.cats.concat([d]), none: false};
    practiceAnswer = v; render(); return;
  }
  const row = current().row;
  if (MOS) { answers[row] = Number(d); save(); if (pos < S.items.length - 1) go(1); else render(); return; }
  let v = answers[row] || {cats: [], none: false};
  if (d === "none") v = {cats: [], none: !v.none};
  else { const cats = v.cats.indexOf(d) >= 0 ? v.cats.filter(c => c !== d) : v.cats.concat([d]);
    v = {cats: S.categories.map(c => c.code).filter(c => cats.indexOf(c) >= 0), none: false}; }
  answers[row] = v; save(); render();
}

function begin(r) {
  rater = r; order = raterOrder(r);
  const st = load(r); answers = st.answers || {}; pos = Math.min(st.pos || 0, S.items.length - 1);
  practiced = !!st.practiced || !S.practice; practicing = !practiced; practiceAnswer = undefined;
  $("start").classList.add("hidden"); $("work").classList.remove("hidden");
  ["change", "export"].forEach(id => $(id).classList.remove("hidden"));
  $("who").textContent = "rater: " + r;
  save(); render(); settle();
}

// ---- export
function csvField(x) { x = String(x); return /[",\n\r]/.test(x) ? '"' + x.replace(/"/g, '""') + '"' : x; }
function exportCsv() {
  let lines;
  if (MOS) {
    lines = [["study", "rater", "row_id", "item_id", "rating"]].concat(S.items.map(it =>
      [S.id, rater, it.row, it.item, isDone(answers[it.row]) ? answers[it.row] : ""]));
  } else {
    const codes = S.categories.map(c => c.code);
    lines = [["study", "rater", "row_id"].concat(codes, ["no_error"])].concat(S.items.map(it => {
      const v = answers[it.row];
      if (!isDone(v)) return [S.id, rater, it.row].concat(codes.map(() => ""), [""]);
      return [S.id, rater, it.row].concat(codes.map(c => v.cats.indexOf(c) >= 0 ? 1 : 0), [v.none ? 1 : 0]);
    }));
  }
  const text = lines.map(l => l.map(csvField).join(",")).join("\n") + "\n";
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], {type: "text/csv"}));
  a.download = S.kind + "_" + rater + "_" + S.id + ".csv";
  document.body.appendChild(a); a.click(); a.remove();
  const left = S.items.length - nDone();
  $("notice").textContent = "Saved " + a.download + (left ? " (" + left + " not answered yet)" : "") + ".";
}

// ---- wiring
$("instructions").innerHTML = instructionsHtml();
$("choices").innerHTML = choicesHtml();
$("question").textContent = MOS ? "How intelligible is this instruction?" : "Which error(s) does this instruction make?";
$("keys").innerHTML = MOS ? "Keys: <b>1</b>-<b>5</b> rate and go on &middot; <b>&larr;</b> <b>&rarr;</b> move" :
  "Keys: <b>1</b>-<b>5</b> toggle a category &middot; <b>0</b> no error &middot; <b>&rarr;</b>/Enter next &middot; <b>&larr;</b> previous";
document.querySelectorAll(".choice").forEach(b => b.addEventListener("click", () => { answer(b.dataset.v); settle(); }));
$("prev").addEventListener("click", () => { go(-1); settle(); });
$("next").addEventListener("click", () => { go(1); settle(); });
$("gap").addEventListener("click", () => { goToGap(); settle(); });
$("export").addEventListener("click", exportCsv);
$("change").addEventListener("click", () => { localStorage.removeItem(PREFIX + "last-rater"); location.reload(); });
$("begin").addEventListener("click", () => {
  const r = $("rater").value.trim();
  if (!/^[A-Za-z0-9_-]{1,40}$/.test(r)) { $("start-error").textContent = "Please type an id of letters, digits, - or _."; return; }
  begin(r);
});
$("rater").addEventListener("keydown", e => { if (e.key === "Enter") { e.preventDefault(); e.stopPropagation(); $("begin").click(); } });
document.addEventListener("keydown", e => {
  if (rater === null || e.ctrlKey || e.metaKey || e.altKey) return;
  if (e.key === "ArrowRight" || (!MOS && e.key === "Enter")) { e.preventDefault(); go(1); }
  else if (e.key === "ArrowLeft") { e.preventDefault(); go(-1); }
  else if (/^[1-5]$/.test(e.key)) { e.preventDefault(); answer(MOS ? e.key : S.categories[Number(e.key) - 1].code); }
  else if (!MOS && e.key === "0") { e.preventDefault(); answer("none"); }
});
const last = localStorage.getItem(PREFIX + "last-rater");
if (last) begin(last); else $("rater").focus();
</script>
</body>
</html>
"""
