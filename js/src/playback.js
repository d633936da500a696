// Playback of a baked clip (bone matrices at a frame rate) at the display rate, in the browser:
// the kernel sends the clip once; `time` and `playing` (linked to a slider and a play button on
// the client) drive it, and the kernel hears of the time now and then.

import { f32 } from "./util.js";

// How often the kernel (and a time slider linked to the view) hears of the time while a clip
// plays: each time, the linked slider is laid out again and the kernel's widget may answer with
// updates of its own (in a big notebook, a relayout of the page), main-thread work that a frame
// waits for.  Every SYNC_MS at most, and only after SYNC_FRAMES frames drawn, so that where
// frames are slow (software WebGL) the syncs stay a small share of them; at a pause or the
// end, at once.
const SYNC_MS = 500;
const SYNC_FRAMES = 10;

export class Playback {
  // model: the view's model; show(M): upload float32 matrices; drawNow(): draw in this task;
  // caption(text): the line shown over the view
  constructor(model, { show, drawNow, caption, alive }) {
    Object.assign(this, { model, show, drawNow, caption, alive });
    this.stats = { frames: 0, started: 0, lastSync: 0, sinceSync: 0, t0: 0, time0: 0, last: -1 };
    this.shown = -1; // the clip frame shown (-1: the pose, not the clip)
    this.time = null; // the time shown, as the browser knows it (ahead of the model while playing)
    this.ownTime = false;
    this.tick = (now) => this.step(now); // one callback for every animation frame (no allocation per frame)
  }

  get clip() {
    const clip = this.model.get("clip");
    return clip && clip.n_frames ? clip : null;
  }

  frameAt(t) {
    const clip = this.clip;
    if (!clip) return null;
    return Math.min(clip.n_frames - 1, Math.max(0, Math.round((t - clip.start) * clip.fps)));
  }

  showAt(t) {
    const clip = this.clip;
    const i = this.frameAt(t);
    if (i === null) return;
    if (!this.data || this.data.source !== clip.matrices) {
      // each frame's matrices as a view made once per clip, not once per frame drawn
      const M = f32(clip.matrices);
      const size = M.length / clip.n_frames;
      const frames = Array.from({ length: clip.n_frames }, (_, k) => M.subarray(size * k, size * (k + 1)));
      this.data = { source: clip.matrices, frames };
    }
    this.show(this.data.frames[i]);
    this.shown = i;
    this.caption(clip.captions ? clip.captions[i] : "");
  }

  start() {
    const clip = this.clip;
    if (!clip) return;
    const now = performance.now();
    const end = clip.start + (clip.n_frames - 1) / clip.fps;
    let time = this.model.get("time");
    if (time >= end - 1e-9) time = clip.start;
    Object.assign(this.stats, { t0: now, time0: time, frames: 0, started: now, lastSync: now, sinceSync: 0, last: -1 });
    cancelAnimationFrame(this.handle);
    this.handle = requestAnimationFrame(this.tick);
  }

  stop() {
    cancelAnimationFrame(this.handle);
  }

  // paused: the kernel and a linked slider hear where (playback told them only now and then)
  pause() {
    this.stop();
    if (this.time !== null && this.time !== this.model.get("time")) this.tell(this.time);
  }

  tell(t, done = false) {
    this.stats.lastSync = performance.now();
    this.stats.sinceSync = 0;
    this.ownTime = true;
    this.model.set("time", t);
    if (done) this.model.set("playing", false);
    this.model.save_changes();
    this.ownTime = false;
  }

  step(now) {
    const clip = this.clip;
    if (!this.model.get("playing") || !clip || !this.alive()) return;
    const end = clip.start + (clip.n_frames - 1) / clip.fps;
    let t = this.stats.time0 + (now - this.stats.t0) / 1000;
    let done = false;
    if (t > end) {
      if (this.model.get("loop") && end > clip.start) t = clip.start + ((t - clip.start) % (end - clip.start));
      else [t, done] = [end, true];
    }
    this.time = t;
    const i = this.frameAt(t);
    if (i !== this.stats.last) {
      this.stats.last = i;
      this.stats.frames += 1;
      this.stats.sinceSync += 1;
      this.showAt(t);
      this.drawNow(); // in this animation frame, not the next
    }
    if (done || (now - this.stats.lastSync > SYNC_MS && this.stats.sinceSync >= SYNC_FRAMES)) this.tell(t, done);
    if (!done) this.handle = requestAnimationFrame(this.tick);
  }

  // onPose(): show the pose again (the source went back to "pose")
  handlers(onPose) {
    const m = this.model;
    const clipShown = () => m.get("source") === "clip";
    return {
      "change:clip": () => clipShown() && this.showAt(this.time ?? m.get("time")),
      "change:source": () => {
        if (clipShown()) return this.showAt(m.get("time"));
        this.shown = -1;
        this.caption("");
        onPose();
      },
      "change:time": () => {
        if (this.ownTime) return;
        if (m.get("playing")) {
          // while playing, a linked slider echoes the time back (rounded to its step): only a
          // real jump (someone scrubbing) moves the playback
          if (Math.abs(m.get("time") - (this.time ?? 0)) < 0.25) return;
          Object.assign(this.stats, { t0: performance.now(), time0: m.get("time") });
        }
        this.time = m.get("time");
        if (clipShown()) this.showAt(m.get("time"));
      },
      "change:playing": () => (m.get("playing") ? this.start() : this.pause()),
    };
  }

  // what the page shows when the view is made: a clip playing, a paused clip frame, or nothing
  resume() {
    if (this.model.get("playing")) this.start();
    else if (this.model.get("source") === "clip") this.showAt(this.model.get("time"));
  }
}
