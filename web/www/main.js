// The page: draws what the Rust module (pkg/flapai_web.js) computes, reads the keys, the mouse
// and touch, and moves data between the module, the training worker and the screen.
//
// URL parameters (what the browser tests use, and links can share): mode=play|watch|train|bench,
// agent=NAME, course=K, cap=N, speed=1|4|16|max, recipe=paper|solved, seed=S, autostart=1.

import init, { Game, Agent, bench_feature_steps } from './pkg/flapai_web.js';

const WIDTH = 288, HEIGHT = 512, FPS = 30;
const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

// What the tests read (and a curious person can, from the console).
const hooks = { ready: false, errors: [], playLog: [], watchResult: null, trainResult: null, benchResult: null };
window.flapai = hooks;
const say = (text) => { $('message').textContent = text; };
const fail = (e) => { const text = String(e && e.message || e); hooks.errors.push(text); say(text); };
window.addEventListener('error', (e) => fail(e.error || e.message));
window.addEventListener('unhandledrejection', (e) => fail(e.reason));

const canvas = $('game'), ctx = canvas.getContext('2d'), image = ctx.createImageData(WIDTH, HEIGHT);
function draw(pixels) { image.data.set(pixels); ctx.putImageData(image, 0, 0); }
function banner(text) { $('banner').hidden = !text; $('banner').textContent = text || ''; }

// ---- modes ----
let mode = null;
const modes = { play: null, watch: null, train: null, bench: null };
function setMode(name) {
  if (!(name in modes)) name = 'play';
  mode = name;
  for (const b of document.querySelectorAll('#modes button')) b.classList.toggle('on', b.dataset.mode === name);
  for (const m of document.querySelectorAll('.mode')) m.classList.toggle('on', m.id === 'mode-' + name);
  $('stage').hidden = name === 'train' || name === 'bench'; // they draw no game
  say('');
  modes[name].enter();
}
for (const b of document.querySelectorAll('#modes button')) b.onclick = () => setMode(b.dataset.mode);

// ---- the frame clock: `tick` runs at the game's 30 frames a second ----
let last = performance.now(), owed = 0;
function frame(now) {
  owed = Math.min(owed + (now - last) / (1000 / FPS), 4); // after a pause, no burst of frames
  last = now;
  while (owed >= 1) { owed -= 1; modes[mode].tick?.(); }
  modes[mode].draw?.();
  requestAnimationFrame(frame);
}

// ---- sound: short tones, made here (no files) ----
let audio = null;
function beep(freq, ms, type = 'square') {
  if (!$('sound').checked) return;
  try {
    audio ??= new AudioContext();
    const osc = audio.createOscillator(), gain = audio.createGain();
    osc.type = type; osc.frequency.value = freq;
    gain.gain.setValueAtTime(0.06, audio.currentTime);
    gain.gain.exponentialRampToValueAtTime(0.0001, audio.currentTime + ms / 1000);
    osc.connect(gain).connect(audio.destination);
    osc.start(); osc.stop(audio.currentTime + ms / 1000);
  } catch { /* no audio here: play on in silence */ }
}
$('sound').checked = localStorage.getItem('flapai-sound') !== 'off';
$('sound').onchange = () => localStorage.setItem('flapai-sound', $('sound').checked ? 'on' : 'off');

// ---- play ----
modes.play = (() => {
  let game = null, started = false, flap = false, dirty = true;
  let best = Number(localStorage.getItem('flapai-best') || 0);
  function fresh() {
    const seed = params.has('seed') && mode === 'play' && !game ? Number(params.get('seed'))
      : Math.floor(Math.random() * 2 ** 31);
    game?.free();
    game = new Game(seed);
    started = false; flap = false; dirty = true;
    hooks.playLog = []; hooks.playSeed = seed; hooks.playOver = false;
    $('play-seed').textContent = seed;
    $('play-score').textContent = 0;
    $('play-best').textContent = best;
    banner('Space, click or tap to flap');
  }
  function press() {
    if (mode !== 'play') return;
    if (game.over()) { fresh(); return; }
    started = true; flap = true; banner('');
  }
  window.addEventListener('keydown', (e) => {
    // Only in play, and not while a field has the keys: elsewhere space presses buttons.
    const typing = e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement;
    if (mode === 'play' && !typing && (e.code === 'Space' || e.code === 'ArrowUp')) {
      e.preventDefault();
      if (!e.repeat) press();
    }
  });
  canvas.addEventListener('pointerdown', (e) => { e.preventDefault(); press(); });
  return {
    enter() { fresh(); },
    tick() {
      if (!started || game.over()) return;
      const before = game.score();
      const over = game.step(flap);
      hooks.playLog.push({ action: flap ? 1 : 0, y: game.bird_y(), score: game.score() });
      if (flap) beep(660, 60);
      flap = false; dirty = true;
      if (game.score() > before) beep(990, 90, 'sine');
      $('play-score').textContent = game.score();
      if (over) {
        hooks.playOver = true;
        beep(160, 300, 'sawtooth');
        if (game.score() > best) { best = game.score(); localStorage.setItem('flapai-best', best); }
        $('play-best').textContent = best;
        banner(`Score ${game.score()}. Press to play again`);
      }
    },
    draw() { if (dirty) { draw(game.picture()); dirty = false; } },
  };
})();

// ---- agents: the shipped ones (agents/index.json, written by web/build.sh) and the user's ----
const agents = new Map(); // name -> { about, load: () => Promise<Agent>, agent }
async function agentNamed(name) {
  const entry = agents.get(name);
  if (!entry) throw new Error(`no agent named ${name}: ${[...agents.keys()].join(', ')}`);
  entry.agent ??= await entry.load();
  return entry.agent;
}
function addAgent(name, about, load, select = false) {
  agents.set(name, { about, load, agent: null });
  if (![...$('agent').options].some((o) => o.value === name)) $('agent').add(new Option(name, name));
  if (select) $('agent').value = name;
}
async function shippedAgents() {
  const list = await (await fetch('agents/index.json')).json();
  for (const a of list) {
    addAgent(a.name, a.about, async () => {
      const [config, ckpt] = await Promise.all([
        fetch(`agents/${a.name}/config.json`).then((r) => r.text()),
        fetch(`agents/${a.name}/agent.ckpt`).then((r) => r.arrayBuffer()),
      ]);
      return Agent.load(config, new Uint8Array(ckpt), a.name);
    });
  }
}
$('agent-files').onchange = async () => {
  try {
    const files = [...$('agent-files').files];
    const config = files.find((f) => f.name.endsWith('.json'));
    const ckpt = files.find((f) => f.name.endsWith('.ckpt'));
    if (!config || !ckpt) throw new Error('choose both files of an exported agent: its config.json and its .ckpt');
    const agent = Agent.load(await config.text(), new Uint8Array(await ckpt.arrayBuffer()), ckpt.name);
    const name = `yours: ${ckpt.name}`;
    addAgent(name, '', async () => agent, true);
    agents.get(name).agent = agent;
    modes.watch.pick();
  } catch (e) { fail(e); }
};

// ---- watch ----
modes.watch = (() => {
  let watch = null, agent = null, name = null, running = false, dirty = false, stepMs = 0, steps = 0;
  const framesCtx = $('frames').getContext('2d');
  async function pick() {
    try {
      name = $('agent').value;
      agent = await agentNamed(name);
      $('agent-about').textContent = agent.describe();
      $('sees').querySelector('table').hidden = agent.sees_frames();
      $('frames').hidden = !agent.sees_frames();
      restart(false);
    } catch (e) { fail(e); }
  }
  function restart(run) {
    if (!agent) return;
    watch?.free();
    watch = agent.watch(Number($('course').value));
    running = run; dirty = true; stepMs = 0; steps = 0;
    $('watch-result').textContent = '';
    banner(run ? '' : 'Press "Play the course"');
  }
  function step() {
    const t0 = performance.now();
    const over = watch.step();
    stepMs += performance.now() - t0; steps += 1;
    dirty = true;
    const cap = Number($('cap').value);
    if (over || watch.score() >= cap) finish(cap);
    return !running;
  }
  function finish(cap) {
    running = false;
    const score = Math.min(watch.score(), cap);
    const k = Number($('course').value);
    hooks.watchResult = { agent: name, course: k, cap, score, steps: watch.steps(), msPerStep: stepMs / steps };
    $('watch-result').textContent = `Score ${score} on course ${k} at cap ${cap}: what ` +
      `flapai eval --first-course ${1e9 + k} --episodes 1 --max-score ${cap} gives.`;
    banner(`Score ${score}`);
  }
  $('agent').onchange = pick;
  $('watch-start').onclick = () => restart(true);
  $('watch-pause').onclick = () => { if (watch && !watch.over()) running = !running; };
  $('course').onchange = () => restart(false);
  function showFrames(obs) {
    const k = obs.length / 6400, img = framesCtx.createImageData(80 * k, 80);
    for (let f = 0; f < k; f++) for (let i = 0; i < 6400; i++) {
      const v = Math.round(obs[f * 6400 + i] * 255), at = ((i / 80 | 0) * 80 * k + f * 80 + i % 80) * 4;
      img.data[at] = img.data[at + 1] = img.data[at + 2] = v; img.data[at + 3] = 255;
    }
    $('frames').width = 80 * k;
    framesCtx.putImageData(img, 0, 0);
  }
  return {
    pick,
    enter() {
      if (!agent) pick(); else restart(false);
    },
    tick() {
      if (!running || !watch) return;
      const speed = $('speed').value;
      if (speed === 'max') {
        const until = performance.now() + 25;
        while (running && performance.now() < until) step();
      } else {
        for (let i = 0; i < Number(speed) && running; i++) step();
      }
    },
    draw() {
      if (!dirty || !watch) return;
      dirty = false;
      draw(watch.picture());
      const [flap, idle] = watch.q_values();
      const lo = Math.min(flap, idle), hi = Math.max(flap, idle), span = Math.max(hi - lo, 1e-9);
      for (const [id, q] of [['q-flap', flap], ['q-idle', idle]]) {
        $(id).value = steps ? 0.1 + 0.9 * (q - lo) / span : 0;
        $(id + '-n').textContent = steps ? q.toFixed(3) : '';
      }
      $('action').textContent = steps ? (watch.flapped() ? 'flap' : 'idle') : '-';
      $('watch-score').textContent = watch.score();
      $('watch-steps').textContent = watch.steps();
      $('watch-time').textContent = steps ? `${(stepMs / steps).toFixed(3)} ms a step (a frame lasts 33 ms)` : '';
      if (agent.sees_frames()) showFrames(watch.observation());
      else {
        const [x, y, v] = watch.features();
        $('f-x').textContent = x.toFixed(0); $('f-y').textContent = y.toFixed(0); $('f-v').textContent = v.toFixed(0);
      }
    },
  };
})();

// ---- train: the worker trains, this side draws the curve ----
modes.train = (() => {
  let worker = null, scores = [], validations = [], episodes = 1, t0 = 0, trained = null, asked = null;
  const cctx = $('curve').getContext('2d');
  function plot() {
    const w = $('curve').width, h = $('curve').height, pad = 30;
    cctx.clearRect(0, 0, w, h);
    cctx.fillStyle = '#8884'; cctx.fillRect(pad, 0, w - pad, h - pad);
    // A mean over the last 100 episodes, and the validations.
    const avg = []; let sum = 0;
    for (let i = 0; i < scores.length; i++) { sum += scores[i]; if (i >= 100) sum -= scores[i - 100]; avg.push(sum / Math.min(i + 1, 100)); }
    const top = Math.max(10, ...avg, ...validations.map((v) => v[1]));
    const x = (e) => pad + (w - pad) * e / episodes, y = (s) => (h - pad) * (1 - s / top);
    cctx.strokeStyle = '#3a8f3a'; cctx.lineWidth = 1.5; cctx.beginPath();
    const every = Math.max(1, Math.floor(avg.length / 400));
    for (let i = 0; i < avg.length; i += every) cctx.lineTo(x(i + 1), y(avg[i]));
    cctx.stroke();
    cctx.fillStyle = '#c60';
    for (const [e, m] of validations) cctx.fillRect(x(e) - 2, y(m) - 2, 4, 4);
    cctx.fillStyle = '#888'; cctx.font = '11px sans-serif';
    cctx.fillText(`${top.toFixed(0)}`, 2, 10); cctx.fillText('0', 2, h - pad);
    cctx.fillText(`episode ${episodes}`, w - 80, h - 8);
    cctx.fillText('mean of 100 episodes', pad + 4, 12);
    cctx.fillStyle = '#c60'; cctx.fillText('validation (20 courses, cap 1000)', pad + 4, 26);
  }
  function start() {
    worker?.terminate();
    scores = []; validations = []; trained = null;
    const recipe = $('recipe').value, seed = Number($('train-seed').value);
    worker = new Worker('./worker.js', { type: 'module' });
    worker.onerror = (e) => fail(e.message || 'the training worker failed');
    worker.onmessage = ({ data }) => {
      if (data.error) { fail(data.error); return; }
      if (data.started) { episodes = data.episodes; t0 = performance.now(); }
      if (data.scores) scores.push(...data.scores);
      if (data.validation !== undefined) validations.push([data.episode, data.validation]);
      if (data.checkpoint) {
        trained = Agent.load(data.config, data.checkpoint, `trained in this page (${recipe}, seed ${seed})`);
        asked?.(trained); asked = null;
      }
      const s = ((performance.now() - t0) / 1000).toFixed(1);
      $('train-status').textContent = `${recipe}, seed ${seed}: episode ${scores.length} of ${episodes}, ${s} s` +
        (data.evaluating ? '; evaluating on the protocol\'s courses' : '');
      if (data.eval) {
        const e = data.eval;
        hooks.trainResult = { recipe, seed, episodes: scores.length, trainSeconds: data.trainSeconds, seconds: Number(s), eval: e };
        $('train-result').textContent = `Trained ${scores.length} episodes in ${data.trainSeconds.toFixed(1)} s. ` +
          `On the protocol's ${e.episodes} courses (cap ${e.max_score}): mean ${e.mean.toFixed(2)}, std ` +
          `${e.std.toFixed(2)}, max ${e.max}, as flapai train reports it (the paper's best row: 209.298).`;
      }
      plot();
    };
    worker.postMessage({ train: recipe, seed });
    $('train-result').textContent = '';
  }
  async function playLearned() {
    if (!worker) { say('train first'); return; }
    const agent = await new Promise((resolve) => { asked = resolve; worker.postMessage({ snapshot: true }); });
    const name = `trained here (${$('recipe').value}, episode ${scores.length})`;
    addAgent(name, '', async () => agent, true);
    agents.get(name).agent = agent;
    setMode('watch');
    await modes.watch.pick();
    $('watch-start').click();
  }
  $('train-start').onclick = start;
  $('train-stop').onclick = () => worker?.postMessage({ stop: true });
  $('train-play').onclick = () => playLearned().catch(fail);
  return {
    start,
    enter() { plot(); if (params.get('autostart') && mode === 'train' && !worker) start(); },
  };
})();

// ---- bench ----
modes.bench = {
  enter() { if (params.get('autostart')) this.run(); },
  run() {
    bench_feature_steps(1e6); // warm up
    let steps = 0; const t0 = performance.now();
    while (performance.now() - t0 < 1000) steps += bench_feature_steps(1e6);
    const perSecond = steps / ((performance.now() - t0) / 1000);
    hooks.benchResult = { stepsPerSecond: perSecond };
    $('bench-result').textContent = `${(perSecond / 1e6).toFixed(1)} M frames/s (the paper's features, one game)`;
  },
};
$('bench-run').onclick = () => modes.bench.run();

// ---- start ----
try {
  await init();
  await shippedAgents();
  for (const [key, id] of [['agent', 'agent'], ['course', 'course'], ['cap', 'cap'], ['speed', 'speed'], ['recipe', 'recipe'], ['seed', 'train-seed']]) {
    if (params.has(key)) $(id).value = params.get(key);
  }
  setMode(params.get('mode') || 'play');
  if (mode === 'watch' && params.get('autostart')) { await modes.watch.pick(); $('watch-start').click(); }
  requestAnimationFrame(frame);
  hooks.ready = true;
} catch (e) { fail(e); }
