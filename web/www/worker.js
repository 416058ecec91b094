// The training worker: trains a tabular recipe with the Rust module's Trainer, in chunks of
// episodes, and posts the scores, a validation every 250 episodes, a snapshot of the policy when
// asked, and the final evaluation on the protocol's courses. The page stays responsive: all of
// this runs off its thread.

import init, { Trainer } from './pkg/flapai_web.js';

const ready = init();
let trainer = null, stop = false, snapshot = false;

function post(message, transfer = []) { self.postMessage(message, transfer); }
function sendCheckpoint() {
  const checkpoint = trainer.checkpoint();
  post({ checkpoint, config: trainer.config_json() }, [checkpoint.buffer]);
}
const yieldToMessages = () => new Promise((resolve) => setTimeout(resolve, 0));

self.onmessage = async ({ data }) => {
  try {
    if (data.stop) { stop = true; return; }
    if (data.snapshot) { if (trainer) sendCheckpoint(); else snapshot = true; return; }
    if (!data.train) return;
    await ready;
    trainer = new Trainer(data.train, data.seed);
    stop = false;
    const episodes = trainer.episodes();
    post({ started: true, episodes });
    const t0 = performance.now();
    let lastPost = t0, pending = [];
    while (!stop && trainer.episode() < episodes) {
      pending.push(...trainer.train(50));
      const e = trainer.episode();
      if (e % 250 === 0) {
        post({ scores: pending, episode: e, validation: trainer.validate(20, 1000) });
        pending = [];
      } else if (performance.now() - lastPost > 100) {
        post({ scores: pending, episode: e });
        pending = [];
        lastPost = performance.now();
      }
      await yieldToMessages();
      if (snapshot) { snapshot = false; sendCheckpoint(); }
    }
    const trainSeconds = (performance.now() - t0) / 1000;
    post({ scores: pending, episode: trainer.episode(), evaluating: true });
    await yieldToMessages();
    const evaluation = JSON.parse(trainer.evaluate());
    post({ eval: evaluation, trainSeconds, episode: trainer.episode() });
    sendCheckpoint();
  } catch (e) {
    post({ error: String(e && e.message || e) });
  }
};
