// The viser 3-D scene, embedded as an iframe. viser serves its own client on the port that
// GET /api/scene reports; the dashboard tells the service which trial to show and at what time
// (POST /api/scene/show). Newest request wins: a slow answer never queues seeks behind it.
import { get, post } from "./api.js";

const MAX_SEEKS_PER_S = 20;  // as many as ▶ steps a second: a seek costs the server ~5 ms
const SOFTWARE_DPR = 0.5;

// Is WebGL drawn in software here (SwiftShader, llvmpipe, or no WebGL at all)?
export function softwareWebGL() {
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) return true;
    const ext = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(name);
  } catch {
    return true;
  }
}

export class Scene {
  constructor({ frame, status, trialSelect, caption, views = [] }) {
    this.frame = frame;
    this.status = status;
    this.trialSelect = trialSelect;
    this.caption = caption;
    this.runId = null;
    this.trialIndex = null;
    this.duration = 0;
    this.loadedKey = null;
    this.busy = false;
    this.wanted = null;
    this.shown = null;      // the last frame the service reported {trial, t_s, frame, ...}
    this.lastSeek = -Infinity;
    this.seeks = 0;         // seeks answered (bench/bench_dashboard.py reads it)
    this.onTrialChanged = null;
    this.onDurationChanged = null;  // the shown trial's length changed (a running one growing)
    trialSelect.addEventListener("change", () => this.seek(Number(trialSelect.value), 0));
    this.views = views;
    for (const button of views) button.addEventListener("click", () => this.setView(button.dataset.view));
  }

  // Point the browsers' cameras (POST /api/scene/view): framed workspace, side, or the left eye.
  async setView(kind) {
    try {
      this.view = await post("/api/scene/view", { view: kind });
      for (const b of this.views) b.setAttribute("aria-pressed", String(b.dataset.view === kind));
    } catch (err) {
      this.status.textContent = err.message;
    }
  }

  async connect() {
    try {
      const info = await get("/api/scene");
      this.info = info;
      const host = info.host === "0.0.0.0" || info.host === "::" ? location.hostname : info.host;
      // Without a GPU the browser draws viser's WebGL on the CPU, which the simulation shares:
      // there the scene renders at half resolution (viser's fixedDpr), a quarter of the pixels.
      const software = softwareWebGL();
      const params = software ? `?fixedDpr=${SOFTWARE_DPR}` : "";
      this.frame.src = `${location.protocol}//${host}:${info.port}/${params}`;
      this.frame.dataset.renderer = software ? "software" : "gpu";
      this.status.textContent = `viser on port ${info.port}` +
        (software ? " · software rendering (no GPU): drawn at half resolution" : "");
    } catch (err) {
      this.status.textContent = `3-D scene unavailable: ${err.message}`;
    }
  }

  setTrials(runId, trials) {
    const done = trials.filter((t) => t.status === "done");
    if (runId !== this.runId) {
      this.runId = runId;
      this.loadedKey = null;
      this.trialIndex = null;
    }
    // The trial the scene shows wins over the select's old value: a followed running trial had
    // no option when it was shown, and the select must not say another one once it is stored.
    const keep = this.trialIndex !== null ? String(this.trialIndex) : this.trialSelect.value;
    this.trialSelect.replaceChildren(...done.map((t) => {
      const ok = t.outcome?.success;
      return new Option(`#${t.index} ${t.condition}${ok === true ? " ✓ lifted" : ok === false ? " ✗ " + (t.outcome.failure ?? "failed") : ""}`, String(t.index));
    }));
    if (this.trialIndex !== null) this.selectShown(this.trialIndex);
    else if (keep && [...this.trialSelect.options].some((o) => o.value === keep)) this.trialSelect.value = keep;
    this.trialSelect.dataset.shown = this.trialIndex === null ? "" : String(this.trialIndex);
    if (this.loadedKey === null && this.trialIndex === null && done.length) this.seek(done[0].index, 0);
  }

  // The select says the trial shown; a running one gets an option of its own until it is stored.
  selectShown(trial) {
    const value = String(trial);
    if (![...this.trialSelect.options].some((o) => o.value === value)) {
      this.trialSelect.append(new Option(`#${trial} running…`, value));
    }
    this.trialSelect.value = value;
  }

  // Live: follow the trial the stream replays (without moving the user's selection otherwise).
  // A running trial is followed by the server itself once shown (POST /api/scene/show answers
  // running: true): asking again for every live frame would only cost the server CPU.
  follow(trial, t) {
    if (this.shown?.running && this.shown.run === this.runId && this.shown.trial === trial) return;
    this.seek(trial, t);
  }

  seek(trial, t) {
    if (this.runId === null || trial === null || trial === undefined || Number.isNaN(trial)) return;
    this.wanted = { trial, t };
    if (!this.busy) this.drain();
  }

  // At most MAX_SEEKS_PER_S poses a second: the newest wins, the rest are skipped.
  async paced() {
    const wait = this.lastSeek + 1000 / MAX_SEEKS_PER_S - performance.now();
    if (wait > 0) await new Promise((resolve) => setTimeout(resolve, wait));
    this.lastSeek = performance.now();
  }

  async drain() {
    this.busy = true;
    try {
      while (this.wanted) {
        await this.paced();
        const { trial, t } = this.wanted;
        this.wanted = null;
        const key = `${this.runId}/${trial}`;
        const res = await post("/api/scene/show", { run: this.runId, trial, t_s: Math.max(0, t) });
        this.shown = res;
        this.seeks += 1;
        const duration = Number(res.duration_s ?? 0);
        // the same trial, grown: a followed running trial's duration is how far it has got, and
        // the stored trial shown next under the same number has its whole length
        const grown = key === this.loadedKey && duration !== this.duration;
        this.duration = duration;
        if (grown) this.onDurationChanged?.(duration);
        if (key !== this.loadedKey) {
          this.loadedKey = key;
          this.trialIndex = trial;
          this.selectShown(trial);
          this.onTrialChanged?.({ index: trial, duration_s: this.duration });
        }
        this.caption.textContent = `trial #${trial} · t = ${Number(res.t_s).toFixed(2)} of ${this.duration.toFixed(2)} s` +
          (res.contacts?.length ? ` · contact: ${res.contacts.join(", ")}` : "");
        this.frame.dataset.trial = String(trial);
        this.frame.dataset.frame = String(res.frame);
      }
    } catch (err) {
      this.status.textContent = err.message;
    } finally {
      this.busy = false;
    }
  }
}
