// The Compare tab's statistical comparison: the interaction contrast of two runs of virtual
// subjects, (contrast)_A − (contrast)_B per voxel (GET /api/compare/interaction), with its t map,
// the test it used (paired for the same subjects, else Welch), its rule and its clusters.
import { get, query, imageURL } from "./api.js";

const $ = (id) => document.getElementById(id);

function num(v, digits = 2) {
  return typeof v === "number" && Number.isFinite(v) ? (Number.isInteger(v) ? String(v) : v.toFixed(digits)) : "";
}

export class Interaction {
  constructor({ runA, runB, contrast, pairing, threshold, go, img, caption, table }) {
    Object.assign(this, { runA, runB, contrast, pairing, threshold, go, img, caption, table });
    this.seq = 0;
    go.addEventListener("click", () => this.show());
  }

  // The contrasts run A's protocol analyses, offered for the test.
  prepare(run) {
    const contrasts = run?.protocol?.contrasts ?? [];
    const keep = this.contrast.value;
    this.contrast.replaceChildren(...contrasts.map((c) => new Option(c, c)));
    if (contrasts.includes(keep)) this.contrast.value = keep;
    const subjects = run?.protocol?.subjects;
    this.go.disabled = !contrasts.length || !subjects;
    this.go.title = subjects ? "" : "run A has no virtual subjects: a statistical comparison needs them";
  }

  async show() {
    const a = this.runA.value, b = this.runB.value, contrast = this.contrast.value;
    if (!a || !b || !contrast) return;
    const seq = ++this.seq;
    const t = this.threshold.value.trim();
    const params = { a, b, contrast, pairing: this.pairing.value, ...(t ? { threshold: Number(t) } : {}) };
    this.caption.textContent = "testing…";
    let res;
    try {
      res = await get(`/api/compare/interaction${query(params)}`);
    } catch (err) {
      if (seq !== this.seq) return;
      this.caption.textContent = err.message;
      this.img.removeAttribute("src");
      this.table.tBodies[0]?.replaceChildren();
      return;
    }
    if (seq !== this.seq) return;
    const at = res.source === "threshold" ? `|t(${res.dof})| > ${num(res.threshold)}` : res.rule;
    this.caption.textContent = `${res.interaction} · ${res.test}, ${res.n_subjects.join(" and ")} subjects` +
      ` · clusters at ${at} · peak |t| ${num(res.peak_abs_t)}`;
    this.img.dataset.threshold = res.threshold ?? "";
    imageURL(`/api/compare/interaction.png${query({ ...params, view: "ortho" })}`)
      .then((u) => { if (seq === this.seq) this.img.src = u; })
      .catch((err) => { this.img.alt = err.message; });
    this.rows(res);
  }

  rows(res) {
    const cols = [
      ["cluster", (r) => `${r.cluster}${r.sign}`],
      ["area (model)", (r) => r.area || "—"],
      ["atlas label", (r) => r.label],
      ["peak MNI mm", (r) => r.peak_mni_mm.map((v) => Math.round(v)).join(", ")],
      [`peak t(${res.dof})`, (r) => num(r.peak_t)],
      ["mm³", (r) => num(r.size_mm3, 0)],
    ];
    this.table.tHead.replaceChildren();
    const head = this.table.tHead.insertRow();
    for (const [c] of cols) { const th = document.createElement("th"); th.textContent = c; head.append(th); }
    const body = this.table.tBodies[0] ?? this.table.createTBody();
    body.replaceChildren();
    for (const r of res.clusters) {
      const row = body.insertRow();
      for (const [, f] of cols) row.insertCell().textContent = f(r) ?? "";
    }
    if (!res.clusters.length) {
      const cell = body.insertRow().insertCell();
      cell.colSpan = cols.length;
      cell.textContent = res.threshold === null ? "no voxel passes the FDR rule" : "no cluster at this threshold";
    }
  }
}
