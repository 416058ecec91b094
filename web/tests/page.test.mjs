// The web page in a real browser: Debian's Chromium, headless, driven by puppeteer-core. Each
// mode is checked against the command line: a person's game against `flapai trace`, each
// shipped agent's score on a course against `flapai eval`, the page's training against
// `flapai train`. Screenshots of each mode are kept in $FLAPAI_WEB_ARTIFACTS.
//
// Needs: the page built (web/build.sh), the command line built (cargo build --release), and
// Chromium. Run: cd web && npm ci && npm test. Without Chromium every test says so and skips.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, execFileSync } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import net from 'node:net';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const repo = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const targetDir = process.env.CARGO_TARGET_DIR || path.join(repo, 'target');
const flapai = process.env.FLAPAI_BIN || path.join(targetDir, 'release/flapai');
const dist = process.env.FLAPAI_WEB_DIST || path.join(repo, 'web/dist');
const artifacts = process.env.FLAPAI_WEB_ARTIFACTS || path.join(targetDir, 'web-tests');
const chromium = process.env.FLAPAI_CHROMIUM || ['/usr/bin/chromium', '/usr/bin/chromium-browser']
  .find((p) => existsSync(p));

const missing = !chromium ? 'no Chromium (apt-get install chromium, or set FLAPAI_CHROMIUM)'
  : !existsSync(flapai) ? `no ${flapai} (cargo build --release)`
    : !existsSync(path.join(dist, 'index.html')) ? `no page in ${dist} (web/build.sh)` : null;
if (missing) console.log(`SKIPPED: the web page's browser tests: ${missing}`);
const it = (name, fn) => test(name, { skip: missing || false, timeout: 300_000 }, fn);

let server, origin, browser;
const cli = (...args) => execFileSync(flapai, args, { encoding: 'utf8', cwd: repo });

before(async () => {
  if (missing) return;
  mkdirSync(artifacts, { recursive: true });
  server = spawn(flapai, ['serve', dist, '--addr', '127.0.0.1:0'], { stdio: ['ignore', 'pipe', 'inherit'] });
  origin = await new Promise((resolve, reject) => {
    server.on('exit', (code) => reject(new Error(`flapai serve exited (${code})`)));
    server.stdout.on('data', (d) => {
      const m = String(d).match(/http:\/\/([\d.:]+)\//);
      if (m) resolve(`http://${m[1]}`);
    });
  });
  const puppeteer = (await import('puppeteer-core')).default;
  browser = await puppeteer.launch({
    executablePath: chromium,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage', '--autoplay-policy=no-user-gesture-required'],
  });
});

after(async () => {
  await browser?.close();
  server?.kill();
});

/** A page at `query`, ready, with its console errors collected. */
async function open(query) {
  const page = await browser.newPage();
  await page.setViewport({ width: 1100, height: 900 });
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(`${origin}/?${query}`, { waitUntil: 'load' });
  await page.waitForFunction(() => window.flapai?.ready || window.flapai?.errors.length, { timeout: 60_000 });
  assert.deepEqual(await page.evaluate(() => window.flapai.errors), [], 'the page started without errors');
  return { page, errors };
}

/** Waits for `window.flapai[key]` and gives it. */
async function result(page, key, timeout) {
  await page.waitForFunction((k) => window.flapai[k] || window.flapai.errors.length, { timeout, polling: 200 }, key);
  assert.deepEqual(await page.evaluate(() => window.flapai.errors), []);
  return page.evaluate((k) => window.flapai[k], key);
}

/** One raw request (no client normalizes the path): the status code. */
function status(target) {
  const { hostname, port } = new URL(origin);
  return new Promise((resolve, reject) => {
    const socket = net.connect(Number(port), hostname, () => socket.write(`GET ${target} HTTP/1.1\r\nHost: x\r\n\r\n`));
    let text = '';
    socket.on('data', (d) => { text += d; });
    socket.on('end', () => resolve(Number(text.split(' ')[1])));
    socket.on('error', reject);
  });
}

it('flapai serve serves the page and nothing outside it', async () => {
  assert.equal(await status('/'), 200);
  assert.equal(await status('/pkg/flapai_web_bg.wasm'), 200);
  for (const outside of ['/../Cargo.toml', '/%2e%2e/Cargo.toml', '/%2E%2E%2FCargo.toml', '/..%2f..%2fCargo.toml',
    '/agents/../../Cargo.toml', '/nothing-here']) {
    assert.equal(await status(outside), 404, outside);
  }
  const wasm = await fetch(`${origin}/pkg/flapai_web_bg.wasm`);
  assert.equal(wasm.headers.get('content-type'), 'application/wasm');
});

it('a key press flaps, and the bird moves as flapai trace says', async () => {
  const { page, errors } = await open('mode=play&seed=11');
  await page.screenshot({ path: path.join(artifacts, 'play-start.png') });
  // A press about every 16 frames keeps the bird near its height; no press after a death (a
  // press then starts a new game, on a course of its own).
  for (let i = 0; i < 6 && !(await page.evaluate(() => window.flapai.playOver)); i++) {
    await page.keyboard.press('Space');
    await new Promise((r) => setTimeout(r, 530));
  }
  const { log, seed } = await page.evaluate(() => ({ log: window.flapai.playLog, seed: window.flapai.playSeed }));
  assert.equal(seed, 11, 'the course of ?seed=11');
  await page.screenshot({ path: path.join(artifacts, 'play.png') });
  assert.ok(log.length > 20, `the game ran: ${log.length} frames`);
  assert.equal(log[0].action, 1, 'the first key press flapped');
  assert.ok(log.filter((s) => s.action).length >= 2, 'later presses flapped too');
  const trace = cli('trace', '--seed', '11', '--actions', log.map((s) => s.action).join(','))
    .trim().split('\n').map((l) => JSON.parse(l));
  assert.equal(trace.length, log.length);
  log.forEach((s, t) => {
    assert.equal(s.y, trace[t].y, `the bird's height at frame ${t + 1}`);
    assert.equal(s.score, trace[t].score);
  });
  assert.deepEqual(errors, []);
});

// Each shipped agent on a course of the protocol, played in the page step by step at full
// speed, against `flapai eval` on that course at the same cap.
for (const [name, folder, course, cap] of [
  ['solved', 'checkpoints/pretrained/solved', 3, 10000],
  ['ffnn', 'checkpoints/pretrained/ffnn', 2, 1000],
  ['cnn', 'checkpoints/pretrained/cnn', 0, 40],
]) {
  it(`the ${name} agent scores on course ${course} what flapai eval gives`, async () => {
    const { page, errors } = await open(`mode=watch&agent=${name}&course=${course}&cap=${cap}&speed=max&autostart=1`);
    const got = await result(page, 'watchResult', 240_000);
    await page.screenshot({ path: path.join(artifacts, `watch-${name}.png`) });
    const want = JSON.parse(cli('eval', folder, '--first-course', String(1e9 + course), '--episodes', '1',
      '--max-score', String(cap), '--json'));
    assert.equal(got.score, want.scores[0], `${name} on course ${course} at cap ${cap}`);
    console.log(`# ${name}: score ${got.score} on course ${course} (cap ${cap}), ${got.steps} frames, ` +
      `${got.msPerStep.toFixed(4)} ms a step in the page`);
    assert.deepEqual(errors, []);
  });
}

it('the paper\'s Q-learning trains in the page to flapai train\'s figure', async () => {
  const { page, errors } = await open('mode=train&recipe=paper&seed=0&autostart=1');
  const got = await result(page, 'trainResult', 280_000);
  await page.screenshot({ path: path.join(artifacts, 'train.png') });
  const dir = mkdtempSync(path.join(tmpdir(), 'flapai-web-train-'));
  try {
    cli('train', '--run-dir', path.join(dir, 'run'), '--quiet');
    const want = JSON.parse(cli('eval', path.join(dir, 'run/checkpoints/episode-00008000.ckpt'), '--json'));
    assert.equal(got.episodes, 8000);
    assert.equal(got.eval.mean, want.mean, 'the page\'s final evaluation is flapai train\'s');
    assert.deepEqual(got.eval.scores, want.scores);
    assert.ok(got.eval.mean > 209.298, `above the paper's Table 1 (209.298): ${got.eval.mean}`);
    console.log(`# training: 8000 episodes in ${got.trainSeconds.toFixed(1)} s in the worker, ` +
      `evaluation mean ${got.eval.mean}`);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
  // The learned policy plays in the page when asked.
  await page.click('#train-play');
  await page.waitForFunction(() => document.querySelector('#agent').value.startsWith('trained here'), { timeout: 30_000 });
  await new Promise((r) => setTimeout(r, 1500));
  await page.screenshot({ path: path.join(artifacts, 'train-play.png') });
  assert.deepEqual(errors, []);
});

it('the simulator\'s speed in the page, beside the command line\'s', async () => {
  const { page, errors } = await open('mode=bench&autostart=1');
  const got = await result(page, 'benchResult', 60_000);
  await page.screenshot({ path: path.join(artifacts, 'bench.png') });
  assert.ok(got.stepsPerSecond > 0);
  const native = JSON.parse(cli('bench', '--seconds', '1'));
  console.log(`# simulator: ${(got.stepsPerSecond / 1e6).toFixed(1)} M frames/s in the page (one thread), ` +
    `native flapai bench in the same run: ${(native.feature_steps_per_s / 1e6).toFixed(1)} M (${native.simd})`);
  assert.deepEqual(errors, []);
});
