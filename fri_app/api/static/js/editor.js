// Protocol editor: pick from the library or write JSON; the service validates as you type and its
// message is shown in place.
import { get, request } from "./api.js";

export class Editor {
  constructor({ select, textarea, errors, citation }) {
    this.select = select;
    this.textarea = textarea;
    this.errors = errors;
    this.citation = citation;
    this.libraryText = "";      // the text of the library protocol as loaded (unedited)
    this.libraryName = null;
    this.timer = null;
    this.seq = 0;
    this.valid = false;
    this.trialsOverride = null;  // Trials / condition, when set: the count shown follows it
    this.onValidated = null;     // (protocol or null) after each check
    select.addEventListener("change", () => this.loadLibrary(select.value));
    textarea.addEventListener("input", () => {
      clearTimeout(this.timer);
      this.timer = setTimeout(() => this.validate(), 300);
    });
    textarea.addEventListener("keydown", (e) => {
      // Tab inserts two spaces; Escape leaves the editor (keyboard users can still move on).
      if (e.key === "Tab" && !e.shiftKey && !e.ctrlKey) {
        e.preventDefault();
        const { selectionStart: a, selectionEnd: b, value } = textarea;
        textarea.value = value.slice(0, a) + "  " + value.slice(b);
        textarea.selectionStart = textarea.selectionEnd = a + 2;
      } else if (e.key === "Escape") {
        textarea.blur();
      }
    });
  }

  async setLibrary(protocols) {
    this.select.replaceChildren();
    for (const p of protocols) this.select.append(new Option(p.title ? `${p.name} — ${p.title}` : p.name, p.name));
    const preferred = protocols.find((p) => p.name === "quick") ?? protocols[0];
    if (preferred) {
      this.select.value = preferred.name;
      await this.loadLibrary(preferred.name);
    }
  }

  async loadLibrary(name) {
    try {
      const proto = await get(`/api/protocols/${encodeURIComponent(name)}`);
      const body = proto.protocol ?? proto;
      this.libraryName = name;
      this.libraryText = JSON.stringify(body, null, 2);
      this.textarea.value = this.libraryText;
      const cites = Array.isArray(body.citation) ? body.citation : (body.citation ? [body.citation] : []);
      this.citation.textContent = [body.description, ...cites.slice(0, 2)].filter(Boolean).join(" · ");
      await this.validate();
    } catch (err) {
      this.show(false, err.message);
    }
  }

  show(ok, text) {
    this.valid = ok;
    this.errors.className = `validation ${ok ? "ok" : "bad"}`;
    this.errors.textContent = text;
    this.textarea.classList.toggle("invalid", !ok);
    this.textarea.classList.toggle("valid", ok);
    this.textarea.setAttribute("aria-invalid", String(!ok));
  }

  setTrialsOverride(n) {
    this.trialsOverride = Number.isInteger(n) && n >= 1 ? n : null;
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.validate(), 200);
  }

  async validate() {
    const seq = ++this.seq;
    let proto;
    try {
      proto = JSON.parse(this.textarea.value);
    } catch (err) {
      this.show(false, `not valid JSON: ${err.message}`);
      this.onValidated?.(null);
      return;
    }
    const own = proto && typeof proto === "object" ? proto.trials_per_condition : undefined;
    const checked = this.trialsOverride !== null && proto && typeof proto === "object"
      ? { ...proto, trials_per_condition: this.trialsOverride } : proto;
    try {
      // Always 200: {valid, error, n_trials}; the error is the service's own sentence.
      const res = await request("POST", "/api/protocols/validate", checked);
      if (seq !== this.seq) return;
      if (res.valid) {
        const per = this.trialsOverride !== null ? ` (${this.trialsOverride} per condition, the protocol says ${own ?? "?"})` : "";
        this.show(true, `valid · ${res.n_trials} trials${per}`);
      } else this.show(false, res.error);
      this.warnings = res.valid ? (res.warnings ?? []) : [];
      this.onValidated?.(res.valid ? { ...(res.protocol ?? proto), trials_per_condition: own } : null);
    } catch (err) {
      if (seq !== this.seq) return;
      this.show(false, err.message);
    }
  }

  // The body of POST /api/runs, or null (with the reason shown) when the editor is not valid JSON.
  // Lesion, connectome, seed and trials go beside it as overrides (the run lists them).
  runRequest() {
    const text = this.textarea.value;
    if (text === this.libraryText && this.libraryName) return { protocol: this.libraryName };
    try {
      return { protocol: JSON.parse(text) };
    } catch (err) {
      this.show(false, `not JSON: ${err.message}`);
      return null;
    }
  }
}
