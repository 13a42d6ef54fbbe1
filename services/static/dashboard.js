/* RoboMorph dashboard: fetches the coordinator's JSON API and draws the pages.
 *
 * No dependencies, nothing loaded from outside the coordinator. Every string from the API
 * (design text, reasoning, prompts, error messages: they come from an LLM) reaches the
 * page through textContent or setAttribute, never innerHTML. Charts are inline SVG.
 *
 * Tokens: where the coordinator needs one to read (ROBOMORPH_READ_ACCESS=token), the page
 * asks for it once, at its first 401, and keeps it the way the run form keeps the API
 * token: in memory, and in this tab's sessionStorage if "remember" is ticked. Every
 * request then carries it, pictures, videos and the XML download included (fetched as
 * blobs, since an <img src> cannot send a header).
 */
"use strict";

(() => {
  const TERMINAL_RUN = ["completed", "cancelled", "failed"];
  const DONE_DESIGN = ["invalid", "evaluated", "failed", "reused", "cancelled"];
  const SVG_NS = "http://www.w3.org/2000/svg";

  // ------------------------------------------------------------------ DOM helpers

  /** A same-origin path (or a fragment), else null: API values never become links elsewhere. */
  function safeUrl(u) {
    if (typeof u !== "string") return null;
    if (u.startsWith("#")) return u;
    if (u.startsWith("/") && !u.startsWith("//") && !u.includes("\\")) return u;
    return null;
  }

  function append(node, kids) {
    for (const k of kids) {
      if (k === null || k === undefined || k === false) continue;
      if (Array.isArray(k)) append(node, k);
      else if (k instanceof Node) node.appendChild(k);
      else node.appendChild(document.createTextNode(String(k)));
    }
    return node;
  }

  function setProps(node, props) {
    for (const [key, value] of Object.entries(props || {})) {
      if (value === null || value === undefined || value === false) continue;
      if (key === "text") node.textContent = String(value);
      else if (key === "class") node.setAttribute("class", value);
      else if (key === "on") for (const [ev, fn] of Object.entries(value)) node.addEventListener(ev, fn);
      else if (key === "width%") node.style.width = `${Math.max(0, Math.min(100, value))}%`;
      else if (key === "href" || key === "src" || key === "action") {
        const url = safeUrl(value);
        if (url !== null) node.setAttribute(key, url);
      } else if (/^on/i.test(key) || key === "style" || key === "innerHTML") {
        throw new Error(`refusing to set ${key}`);
      } else node.setAttribute(key, value === true ? "" : String(value));
    }
    return node;
  }

  function el(tag, props, ...kids) {
    return append(setProps(document.createElement(tag), props), kids);
  }

  function svg(tag, props, ...kids) {
    return append(setProps(document.createElementNS(SVG_NS, tag), props), kids);
  }

  function section(title, id, ...kids) {
    return el("section", { class: "card", id }, el("h2", { text: title }), ...kids);
  }

  /** A container re-rendered only when its input changes (keeps scroll, images, focus). */
  function slot(id) {
    const node = el("div", { id, class: "slot" });
    node.update = (data, build) => {
      const key = JSON.stringify(data);
      if (node.dataset.key === key) return;
      node.dataset.key = key;
      node.replaceChildren(...[build(data)].flat(Infinity).filter((k) => k));
    };
    return node;
  }

  // <details> remember being opened across re-renders
  const openDetails = new Set();
  function details(key, summary, build, openByDefault = false) {
    const d = el("details", { "data-key": key });
    const wasSet = openDetails.has(key) || (openByDefault && !openDetails.has(`closed:${key}`));
    d.appendChild(el("summary", null, summary));
    let auto = false; // the toggle event of our own opening is not the user's choice
    if (wasSet) {
      auto = true;
      d.open = true;
    }
    let built = false;
    const fill = () => {
      if (!built && d.open) {
        built = true;
        append(d, [build()]);
      }
    };
    d.addEventListener("toggle", () => {
      if (auto) {
        auto = false;
        fill();
        return;
      }
      if (d.open) {
        openDetails.add(key);
        openDetails.delete(`closed:${key}`);
      } else {
        openDetails.delete(key);
        openDetails.add(`closed:${key}`);
      }
      fill();
    });
    fill();
    return d;
  }

  function kv(pairs) {
    const dl = el("dl", { class: "kv" });
    for (const [k, v, id] of pairs) {
      if (v === null || v === undefined) continue;
      dl.appendChild(el("dt", { text: k }));
      dl.appendChild(el("dd", { id }, v));
    }
    return dl;
  }

  function table(headers, rows, cls) {
    return el(
      "table",
      { class: cls || "grid" },
      el("thead", null, el("tr", null, headers.map((h) => el("th", { text: h })))),
      el("tbody", null, rows.map((r) => el("tr", null, r.map((c) => (c instanceof Node && c.tagName === "TD" ? c : el("td", null, c)))))),
    );
  }

  function badge(status) {
    return el("span", { class: `badge st-${String(status).replace(/[^a-z_]/gi, "")}`, text: status });
  }

  function pre(text, cls) {
    return el("pre", { class: cls || "code", text: text ?? "" });
  }

  function link(href, text) {
    return el("a", { href, text });
  }

  const runHref = (id) => `/runs/${encodeURIComponent(id)}`;
  const designHref = (id) => `/designs/${encodeURIComponent(id)}`;

  // ------------------------------------------------------------------ formatting

  const isNum = (x) => typeof x === "number" && Number.isFinite(x);
  const fmt = {
    num(x, digits = 3) {
      if (!isNum(x)) return "–";
      if (Math.abs(x) >= 1e5) return x.toExponential(2);
      return x.toFixed(digits);
    },
    int(x) {
      return isNum(x) ? Math.round(x).toLocaleString("en-US") : "–";
    },
    usd(x) {
      if (!isNum(x)) return "–";
      return `$${x.toFixed(x !== 0 && Math.abs(x) < 1 ? 4 : 2)}`;
    },
    dur(s) {
      if (!isNum(s)) return "–";
      if (s < 60) return `${s.toFixed(s < 10 ? 1 : 0)} s`;
      const m = Math.floor(s / 60);
      if (m < 60) return `${m} min ${String(Math.floor(s % 60)).padStart(2, "0")} s`;
      return `${Math.floor(m / 60)} h ${String(m % 60).padStart(2, "0")} min`;
    },
    time(iso) {
      if (!iso) return "–";
      const hasZone = /([zZ]|[+-]\d\d:?\d\d)$/.test(iso);
      const d = new Date(hasZone ? iso : `${iso}Z`);
      return Number.isNaN(d.getTime()) ? String(iso) : d.toLocaleString();
    },
    steps(x) {
      if (!isNum(x)) return "–";
      const a = Math.abs(x);
      if (a >= 1e6) return `${+(x / 1e6).toFixed(2)}M`;
      if (a >= 1e3) return `${+(x / 1e3).toFixed(1)}k`;
      return String(+x.toFixed(2));
    },
    hist(h) {
      if (!h || typeof h !== "object") return "–";
      return Object.entries(h).map(([k, v]) => `${k}: ${v}`).join(", ") || "–";
    },
  };

  // ------------------------------------------------------------------ the token

  const TOKEN_KEY = "robomorph.token";
  let token = sessionStorage.getItem(TOKEN_KEY) || "";

  function keepToken(value, remember) {
    token = value || "";
    if (remember && token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  }

  const authHeaders = () => (token ? { Authorization: `Bearer ${token}` } : {});

  // what waits for a token: each is called again once one is given
  const waiting = [];

  /** Ask for a read-capable token (once per page: later 401s join the same form). */
  function askToken(retry) {
    waiting.push(retry);
    if (document.getElementById("token-form")) return;
    const refused = !!token;
    const app = document.getElementById("app");
    const input = el("input", { name: "read-token", id: "read-token", type: "password", autocomplete: "off", placeholder: "ROBOMORPH_READ_TOKEN or ROBOMORPH_API_TOKEN", required: true });
    const remember = el("input", { type: "checkbox", name: "remember-read-token", checked: true });
    const form = el(
      "form",
      { class: "card token-form", id: "token-form" },
      el("h2", { text: "A token is needed to read" }),
      el("p", { class: refused ? "error" : "muted", text: refused ? "The token was refused (401). Give a read or API token of this coordinator." : "This coordinator shows its runs only to holders of a token (ROBOMORPH_READ_ACCESS=token): its read token or its API token. It is sent as Authorization: Bearer … with this page's requests." }),
      el("div", { class: "fields" }, field("Token", input), el("label", { class: "field check" }, remember, el("span", { text: "remember the token in this tab" }))),
      el("button", { type: "submit", text: "Use token" }),
    );
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      keepToken(input.value.trim(), remember.checked);
      form.remove();
      for (const fn of waiting.splice(0)) fn();
    });
    app.prepend(form);
    input.focus();
  }

  /** A blob: URL for an API file, fetched with the token. */
  async function authedUrl(path) {
    const res = await fetch(path, { headers: authHeaders() });
    if (!res.ok) throw new Error(`${res.status}`);
    return URL.createObjectURL(await res.blob());
  }

  /** An <img> or <video> of an API file: a plain src when no token is kept, else the
   * file fetched with it (data-src keeps the API path). */
  function media(tag, props, path) {
    if (!token) return el(tag, { ...props, src: path });
    const node = el(tag, { ...props, "data-src": path });
    authedUrl(path).then((url) => {
      node.src = url; // a blob: URL made here, not a value from the API
      if (tag === "img") node.addEventListener("load", () => URL.revokeObjectURL(url), { once: true });
    }, () => node.setAttribute("alt", `${props.alt || path} (could not be loaded)`));
    return node;
  }

  /** A link that downloads an API file, with the token when one is kept. */
  function download(props, path, filename) {
    const a = el("a", { ...props, href: path, download: filename });
    a.addEventListener("click", async (ev) => {
      if (!token) return; // the browser follows the link itself
      ev.preventDefault();
      const url = await authedUrl(path);
      const tmp = document.createElement("a");
      tmp.href = url;
      tmp.download = filename;
      document.body.appendChild(tmp);
      tmp.click();
      tmp.remove();
      setTimeout(() => URL.revokeObjectURL(url), 60_000);
    });
    return a;
  }

  // ------------------------------------------------------------------ the API

  async function api(path, options) {
    const headers = { Accept: "application/json", ...authHeaders() };
    const res = await fetch(path, { cache: "no-store", headers, ...options });
    let body = null;
    try {
      body = await res.json();
    } catch (_) {
      body = null;
    }
    if (!res.ok) {
      const d = body && body.detail;
      const msg = d && typeof d === "object" ? d.message || JSON.stringify(d) : d || res.statusText;
      const err = new Error(`${res.status}: ${msg}`);
      err.status = res.status;
      err.body = body;
      throw err;
    }
    return body;
  }

  /** Call `fn` now and then every `seconds` until it returns true (or a 404). While the
   * tab is hidden nothing is fetched; polling resumes when it is shown again. */
  function poll(fn, seconds, statusNode, liveText) {
    let timer = null;
    let paused = false;
    let stopped = false;
    const say = (state, ...text) => {
      if (!statusNode) return;
      statusNode.dataset.state = state;
      statusNode.replaceChildren(...text.map((t) => (t instanceof Node ? t : document.createTextNode(t))));
    };
    async function tick() {
      timer = null;
      if (document.hidden) {
        paused = true;
        return;
      }
      let stop = false;
      try {
        stop = await fn();
        if (!stop) say("live", `${liveText} Last update ${new Date().toLocaleTimeString()}.`);
      } catch (err) {
        if (err.status === 404) {
          stopped = true;
          say("error", `Not found: ${err.message}. Polling stopped.`);
          return;
        }
        if (err.status === 401) {
          say("error", "Waiting for a token to read (401).");
          askToken(tick);
          return;
        }
        say("error", `Could not reach the API (${err.message}); retrying every ${seconds} s.`);
      }
      if (stop) {
        stopped = true;
        return;
      }
      timer = setTimeout(tick, seconds * 1000);
    }
    document.addEventListener("visibilitychange", () => {
      if (!document.hidden && paused && !stopped && timer === null) {
        paused = false;
        tick();
      }
    });
    tick();
    return { say };
  }

  // ------------------------------------------------------------------ charts

  function niceStep(range, count) {
    const raw = range / Math.max(1, count);
    const mag = 10 ** Math.floor(Math.log10(raw));
    const norm = raw / mag;
    return (norm < 1.5 ? 1 : norm < 3 ? 2 : norm < 7 ? 5 : 10) * mag;
  }

  function ticks(lo, hi, count, integer) {
    let step = niceStep(hi - lo, count);
    if (integer) step = Math.max(1, Math.round(step));
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(+v.toPrecision(12));
    return out;
  }

  /** A line chart. series: [{name, cls, points: [[x, y]...], thin}], bands: [{name, cls,
   * points: [[x, lo, hi]...]}]. Points with a null y are skipped. */
  function lineChart({ series, bands = [], xLabel, yLabel, xDomain, xInteger = false, xFormat, label, id }) {
    const W = 640;
    const H = 260;
    const m = { l: 58, r: 14, t: 12, b: 42 };
    const xs = [];
    const ys = [];
    for (const s of series) for (const [x, y] of s.points) if (isNum(x) && isNum(y)) xs.push(x), ys.push(y);
    for (const b of bands) for (const [x, lo, hi] of b.points) if (isNum(x) && isNum(lo) && isNum(hi)) xs.push(x), ys.push(lo, hi);
    if (!ys.length) return el("p", { class: "muted empty", text: "No data yet." });
    let [x0, x1] = xDomain || [Math.min(...xs), Math.max(...xs)];
    x0 = Math.min(x0, ...xs);
    x1 = Math.max(x1, ...xs);
    if (x0 === x1) (x0 -= 1), (x1 += 1);
    let y0 = Math.min(...ys);
    let y1 = Math.max(...ys);
    const pad = (y1 - y0) * 0.08 || Math.abs(y0) * 0.1 || 1;
    y0 -= pad;
    y1 += pad;
    const px = (x) => m.l + ((x - x0) / (x1 - x0)) * (W - m.l - m.r);
    const py = (y) => H - m.b - ((y - y0) / (y1 - y0)) * (H - m.t - m.b);
    const f = (v) => v.toFixed(1);
    const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, class: "chart", role: "img", "aria-label": label || yLabel, id });
    const grid = svg("g", { class: "grid" });
    for (const t of ticks(y0, y1, 5, false)) {
      grid.appendChild(svg("line", { x1: m.l, x2: W - m.r, y1: f(py(t)), y2: f(py(t)) }));
      grid.appendChild(svg("text", { x: m.l - 6, y: f(py(t) + 4), class: "tick y", text: fmt.steps(t) }));
    }
    for (const t of ticks(x0, x1, 8, xInteger)) {
      grid.appendChild(svg("line", { x1: f(px(t)), x2: f(px(t)), y1: m.t, y2: H - m.b, class: "v" }));
      grid.appendChild(svg("text", { x: f(px(t)), y: H - m.b + 16, class: "tick x", text: (xFormat || fmt.steps)(t) }));
    }
    root.appendChild(grid);
    root.appendChild(svg("line", { x1: m.l, x2: W - m.r, y1: H - m.b, y2: H - m.b, class: "axis" }));
    root.appendChild(svg("line", { x1: m.l, x2: m.l, y1: m.t, y2: H - m.b, class: "axis" }));
    root.appendChild(svg("text", { x: (m.l + W - m.r) / 2, y: H - 6, class: "axis-label", text: xLabel }));
    root.appendChild(svg("text", { x: 14, y: (m.t + H - m.b) / 2, class: "axis-label", transform: `rotate(-90 14 ${(m.t + H - m.b) / 2})`, text: yLabel }));
    for (const b of bands) {
      const pts = b.points.filter(([x, lo, hi]) => isNum(x) && isNum(lo) && isNum(hi));
      if (!pts.length) continue;
      const upper = pts.map(([x, , hi]) => `${f(px(x))},${f(py(hi))}`);
      const lower = pts.map(([x, lo]) => `${f(px(x))},${f(py(lo))}`).reverse();
      if (pts.length === 1) {
        const [x, lo, hi] = pts[0];
        root.appendChild(svg("line", { x1: f(px(x)), x2: f(px(x)), y1: f(py(lo)), y2: f(py(hi)), class: `band-bar ${b.cls}` }));
      } else root.appendChild(svg("polygon", { points: [...upper, ...lower].join(" "), class: `band ${b.cls}` }, svg("title", { text: b.name })));
    }
    for (const s of series) {
      const pts = s.points.filter(([x, y]) => isNum(x) && isNum(y));
      if (!pts.length) continue;
      const cls = `${s.cls}${s.thin ? " thin" : ""}`;
      root.appendChild(svg("polyline", { points: pts.map(([x, y]) => `${f(px(x))},${f(py(y))}`).join(" "), class: `line ${cls}`, "data-series": s.name }));
      if (!s.thin && pts.length <= 200) {
        for (const [x, y] of pts) {
          root.appendChild(svg("circle", { cx: f(px(x)), cy: f(py(y)), r: 3, class: `dot ${s.cls}` }, svg("title", { text: `${s.name}: ${fmt.num(y)} at ${xLabel.toLowerCase()} ${fmt.steps(x)}` })));
        }
      }
    }
    const legend = el("div", { class: "legend" });
    for (const b of bands) legend.appendChild(el("span", null, el("i", { class: `sw band ${b.cls}` }), b.name));
    const named = new Set();
    for (const s of series) {
      if (named.has(s.legend || s.name)) continue;
      named.add(s.legend || s.name);
      legend.appendChild(el("span", null, el("i", { class: `sw ${s.cls}${s.thin ? " thin" : ""}` }), s.legend || s.name));
    }
    return el("figure", { class: "chart-box" }, root, legend);
  }

  function barChart(values, { xLabel, yLabel, id }) {
    const vals = values.map((v) => (isNum(v) ? v : null));
    const finite = vals.filter((v) => v !== null);
    if (!finite.length) return el("p", { class: "muted empty", text: "No rollouts." });
    const W = 640;
    const H = 200;
    const m = { l: 58, r: 14, t: 12, b: 40 };
    let y0 = Math.min(0, ...finite);
    let y1 = Math.max(0, ...finite);
    if (y0 === y1) y1 = 1;
    const pad = (y1 - y0) * 0.08;
    y0 = y0 < 0 ? y0 - pad : y0;
    y1 += pad;
    const n = vals.length;
    const bw = (W - m.l - m.r) / n;
    const py = (y) => H - m.b - ((y - y0) / (y1 - y0)) * (H - m.t - m.b);
    const f = (v) => v.toFixed(1);
    const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, class: "chart", role: "img", "aria-label": yLabel, id });
    const grid = svg("g", { class: "grid" });
    for (const t of ticks(y0, y1, 4, false)) {
      grid.appendChild(svg("line", { x1: m.l, x2: W - m.r, y1: f(py(t)), y2: f(py(t)) }));
      grid.appendChild(svg("text", { x: m.l - 6, y: f(py(t) + 4), class: "tick y", text: fmt.steps(t) }));
    }
    root.appendChild(grid);
    vals.forEach((v, i) => {
      const x = m.l + i * bw;
      if (v === null) {
        root.appendChild(svg("text", { x: f(x + bw / 2), y: f(py(0) - 4), class: "tick x bad", text: "NaN" }));
        return;
      }
      const top = Math.min(py(v), py(0));
      const h = Math.max(1, Math.abs(py(v) - py(0)));
      root.appendChild(svg("rect", { x: f(x + bw * 0.15), y: f(top), width: f(bw * 0.7), height: f(h), class: "bar-rect" }, svg("title", { text: `rollout ${i + 1}: ${fmt.num(v, 4)}` })));
      if (n <= 32) root.appendChild(svg("text", { x: f(x + bw / 2), y: H - m.b + 16, class: "tick x", text: String(i + 1) }));
    });
    root.appendChild(svg("line", { x1: m.l, x2: W - m.r, y1: f(py(0)), y2: f(py(0)), class: "axis" }));
    root.appendChild(svg("text", { x: (m.l + W - m.r) / 2, y: H - 6, class: "axis-label", text: xLabel }));
    return el("figure", { class: "chart-box" }, root);
  }

  /** A stacked bar of design states; `total` is the population. */
  function progressBar(counts, total, label) {
    const bar = el("div", { class: "bar", role: "progressbar", "aria-valuemin": 0, "aria-valuemax": total });
    const done = DONE_DESIGN.reduce((a, k) => a + (counts[k] || 0), 0);
    bar.setAttribute("aria-valuenow", done);
    for (const k of ["evaluated", "reused", "invalid", "failed", "cancelled", "evaluating"]) {
      if (!counts[k]) continue;
      bar.appendChild(el("span", { class: `seg st-${k}`, "width%": (100 * counts[k]) / Math.max(1, total), title: `${k}: ${counts[k]}` }));
    }
    return el("div", { class: "progress" }, bar, el("span", { class: "progress-label", text: label ?? `${done} / ${total}` }));
  }

  function trainingBar(progress) {
    const p = progress || {};
    const done = p.env_steps;
    const total = p.total_env_steps;
    const frac = isNum(done) && isNum(total) && total > 0 ? done / total : null;
    const bar = el("div", { class: "bar thin" });
    if (frac !== null) bar.appendChild(el("span", { class: "seg st-evaluating", "width%": 100 * frac }));
    const bits = [];
    if (frac !== null) bits.push(`${Math.round(100 * frac)}% (${fmt.steps(done)} / ${fmt.steps(total)} steps)`);
    else bits.push("waiting for the first progress report");
    if (p.phase) bits.push(p.phase);
    if (isNum(p.reward)) bits.push(`reward ${fmt.num(p.reward, 2)}`);
    if (isNum(p.eta_s)) bits.push(`ETA ${fmt.dur(p.eta_s)}`);
    return el("div", { class: "progress training" }, bar, el("span", { class: "progress-label", text: bits.join(" · ") }));
  }

  // ------------------------------------------------------------------ the runs page

  async function runsPage(app, seconds) {
    const status = el("p", { class: "poll", id: "poll-status" });
    const list = slot("runs-table");
    const formBox = el("div", { id: "new-run" });
    app.replaceChildren(
      el("h1", { text: "Runs" }),
      status,
      section("All runs", "runs", list),
      section("Start a run", "start", formBox),
    );
    const loadForm = () =>
      api("/dashboard/api/options").then(
        (opts) => formBox.replaceChildren(runForm(opts, () => refresh())),
        (err) => (err.status === 401 ? askToken(loadForm) : formBox.replaceChildren(el("p", { class: "error", text: `Could not load the form options: ${err.message}` }))),
      );
    loadForm();

    async function refresh() {
      const data = await api("/v1/runs?limit=200");
      list.update(data, (d) => {
        if (!d.items.length) return el("p", { class: "muted empty", text: "No runs yet. Start one below." });
        const rows = d.items.map((r) => [
          el("a", { href: runHref(r.id), class: "run-link", text: r.name || r.id.slice(0, 12) }),
          r.experiment || "–",
          badge(r.status),
          r.terrain,
          r.generator,
          `${r.controller} / ${r.preset}`,
          el("span", { class: "gen", text: `${r.current_generation} / ${r.generations_total}` }),
          fmt.num(r.best_fitness),
          fmt.usd(r.cost_usd),
          fmt.time(r.created_at),
        ]);
        return [
          table(["run", "experiment", "status", "terrain", "generator", "controller / preset", "generation", "best fitness", "cost", "created"], rows),
          d.total > d.items.length ? el("p", { class: "muted", text: `Showing the ${d.items.length} newest of ${d.total} runs.` }) : null,
        ];
      });
      return false;
    }
    poll(refresh, seconds, status, `Refreshing every ${seconds} s.`);
  }

  function field(label, input, hint) {
    return el("label", { class: "field" }, el("span", { text: label }), input, hint ? el("small", { class: "muted", text: hint }) : null);
  }

  function select(name, choices, value) {
    return el("select", { name }, choices.map((c) => el("option", { value: c, text: c, selected: c === value })));
  }

  function runForm(opts, onCreated) {
    const d = opts.defaults;
    const e = opts.evolution_defaults;
    const stored = sessionStorage.getItem(TOKEN_KEY);
    const tokenInput = el("input", { name: "token", type: "password", autocomplete: "off", placeholder: "ROBOMORPH_API_TOKEN", required: true });
    if (token) tokenInput.value = token;
    const remember = el("input", { type: "checkbox", name: "remember", checked: !!stored });
    // bounds, default and help of a number input: the RunConfig field's JSON schema (opts.fields)
    const num = (spec, name) =>
      el("input", { name, type: "number", value: spec.default ?? "", min: spec.minimum ?? spec.exclusiveMinimum, max: spec.maximum ?? spec.exclusiveMaximum, step: spec.type === "integer" ? 1 : "any", title: spec.description });
    const evo = (name) => num(opts.fields.evolution[name], name);
    const text = (name, value, placeholder) => el("input", { name, type: "text", value: value ?? "", placeholder });
    const out = el("div", { class: "form-result", id: "form-result", "aria-live": "polite" });
    const form = el(
      "form",
      { class: "run-form", id: "run-form" },
      el(
        "div",
        { class: "fields" },
        field("API token", tokenInput, "Sent as Authorization: Bearer …; kept only in this tab if remembered."),
        el("label", { class: "field check" }, remember, el("span", { text: "remember the token in this tab" })),
        field("Name", text("name", "", "optional label")),
        field("Experiment", text("experiment", "", "groups seeds, e.g. flat-llm")),
        field("Terrain", select("terrain", opts.terrains, d.terrain)),
        field("Generator", select("generator", opts.generators, e.generator)),
        field("Controller", select("controller", opts.controllers, d.controller)),
        field("Preset", select("preset", opts.presets, d.preset), "paper, fast (~1/10), smoke (seconds, CPU)"),
        field("Joints", select("actuation", opts.actuations, opts.sim_defaults.actuation), "position: servos to target angles (RoboGrammar's); torque: motors (the paper's text)"),
        field("Evaluator", select("evaluator", opts.evaluators, d.evaluator), "synthetic is for tests only"),
        field("Generations", evo("generations")),
        field("Population", evo("population")),
        field("Few-shots k", evo("k")),
        field("Seed", evo("seed")),
        field("Seeds", num(opts.fields.seeds, "seeds"), "N runs with seeds seed … seed+N-1 (needs an experiment)"),
        field("LLM model", text("llm_model", e.llm_model)),
        field("LLM endpoint", select("llm_endpoint", opts.llm_endpoints || [], (opts.llm_endpoints || [])[0]), "the endpoints this coordinator allows"),
        field("LLM budget (USD)", evo("budget_usd"), "optional; stops the run when spent"),
        field("LLM calls at once", evo("proposals_in_flight"), "a generation's proposals in flight; the operator caps it"),
      ),
      el("button", { type: "submit", text: "Start run" }),
      out,
    );
    form.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      const v = Object.fromEntries(new FormData(form).entries());
      const seeds = Math.max(1, parseInt(v.seeds || "1", 10));
      keepToken(v.token, remember.checked); // the page's reads use it too
      if (seeds > 1 && !v.experiment) {
        out.replaceChildren(el("p", { class: "error", text: "Name an experiment to group several seeds." }));
        return;
      }
      const evolution = { generator: v.generator, generations: +v.generations, population: +v.population, k: +v.k, llm_model: v.llm_model };
      if (v.llm_endpoint) evolution.llm_endpoint = v.llm_endpoint;
      if (v.budget_usd) evolution.budget_usd = +v.budget_usd;
      if (v.proposals_in_flight) evolution.proposals_in_flight = +v.proposals_in_flight;
      const base = { terrain: v.terrain, controller: v.controller, preset: v.preset, evaluator: v.evaluator, sim_overrides: { actuation: v.actuation }, evolution };
      if (v.name) base.name = v.name;
      if (v.experiment) base.experiment = v.experiment;
      const created = [];
      out.replaceChildren(el("p", { class: "muted", text: "Submitting…" }));
      for (let i = 0; i < seeds; i++) {
        const body = { ...base, evolution: { ...evolution, seed: (+v.seed || 0) + i } };
        try {
          const run = await api("/v1/runs", { method: "POST", body: JSON.stringify(body), headers: { "Content-Type": "application/json", Accept: "application/json", Authorization: `Bearer ${v.token}` } });
          created.push(run);
        } catch (err) {
          const errs = (err.body && err.body.detail && err.body.detail.errors) || [];
          out.replaceChildren(
            el("p", { class: "error", text: err.status === 401 ? "The API token was refused (401)." : `The run was refused: ${err.message}` }),
            errs.length ? el("ul", { class: "error" }, errs.map((x) => el("li", { text: `${x.field}: ${x.message}` }))) : null,
            created.length ? el("p", null, `Created before the error: `, created.map((r) => [link(runHref(r.id), r.id.slice(0, 12)), " "])) : null,
          );
          onCreated();
          return;
        }
      }
      out.replaceChildren(el("p", { class: "ok" }, `Started ${created.length} run${created.length > 1 ? "s" : ""}: `, created.map((r) => [link(runHref(r.id), r.name || r.id.slice(0, 12)), " "])));
      onCreated();
    });
    const host = location.origin;
    const example = JSON.stringify({ terrain: d.terrain, controller: d.controller, preset: d.preset, evolution: { generator: e.generator, generations: e.generations, population: e.population } });
    return el(
      "div",
      null,
      form,
      details("cli", "Or from a terminal", () =>
        el(
          "div",
          null,
          el("p", { text: "POST a RunConfig to /v1/runs with the API token (the schema is in the API docs):" }),
          pre(`curl -X POST ${host}/v1/runs \\\n  -H "Authorization: Bearer $ROBOMORPH_API_TOKEN" \\\n  -H "Content-Type: application/json" \\\n  -d '${example}'`),
          el("p", { text: "or with the CLI (prints the run id):" }),
          pre(`echo '${example}' > run.json\nROBOMORPH_API_TOKEN=… robomorph submit run.json --url ${host}`),
        ),
      ),
    );
  }

  // ------------------------------------------------------------------ the run page

  function countStatuses(items) {
    const c = {};
    for (const d of items) c[d.status] = (c[d.status] || 0) + 1;
    return c;
  }

  async function runPage(app, seconds) {
    const id = app.dataset.runId;
    const enc = encodeURIComponent(id);
    const cache = new Map(); // generation number -> designs, once the generation is done
    const status = el("p", { class: "poll", id: "poll-status" });
    const s = {
      head: slot("run-head"),
      gens: slot("generation-progress"),
      flight: slot("in-flight"),
      chart: slot("fitness-chart"),
      exp: slot("experiment-chart"),
      top: slot("top-designs"),
      cost: slot("llm-cost"),
      stats: slot("generation-stats"),
      diversity: slot("diversity"),
      fewshots: slot("fewshots"),
      invalid: slot("invalid"),
      config: slot("config"),
    };
    const expSection = section("Experiment: mean best-so-far over seeds", "experiment", s.exp);
    expSection.hidden = true;
    app.replaceChildren(
      s.head,
      status,
      section("Progress per generation", "progress", s.gens),
      section("Evaluations in flight", "flight", s.flight),
      section("Fitness per generation", "fitness", s.chart),
      expSection,
      section("Top designs", "top", s.top),
      el("div", { class: "two" }, section("LLM cost", "cost", s.cost), section("Diversity", "diversity-section", s.diversity)),
      section("Statistics per generation", "stats", s.stats),
      section("Invalid proposals and failed evaluations", "invalid-section", s.invalid),
      section("Few-shot designs of each generation", "fewshots-section", s.fewshots),
      section("Configuration", "config-section", s.config),
    );

    async function refresh() {
      // the run first: when it says "completed", everything read after it is final
      const run = await api(`/v1/runs/${enc}`);
      const gens = await api(`/v1/runs/${enc}/generations`);
      const fetched = await Promise.all(
        gens.filter((g) => !cache.has(g.number)).map((g) => api(`/v1/runs/${enc}/designs?generation=${g.number}`).then((d) => [g, d.items])),
      );
      const byGen = new Map(cache);
      for (const [g, items] of fetched) {
        byGen.set(g.number, items);
        if (g.status === "done") cache.set(g.number, items);
      }
      const [exp, llm] = await Promise.all([
        run.experiment ? api(`/dashboard/api/experiments/${encodeURIComponent(run.experiment)}`).catch(() => null) : null,
        run.prompt_tokens || run.completion_tokens || run.cost_usd ? api(`/dashboard/api/runs/${enc}/llm`).catch(() => null) : null,
      ]);
      const terminal = TERMINAL_RUN.includes(run.status);
      renderRun(s, run, gens, byGen, exp, llm);
      expSection.hidden = !(exp && exp.runs.length > 1);
      document.title = `Run ${run.name || run.id.slice(0, 12)} (${run.status}) · RoboMorph`;
      if (terminal) {
        status.dataset.state = "stopped";
        status.textContent = `Run ${run.status}: polling stopped (the page shows the final state; reload to fetch again).`;
      }
      return terminal;
    }
    poll(refresh, seconds, status, `Live: polling the API every ${seconds} s until the run is completed, cancelled or failed.`);
  }

  function renderRun(s, run, gens, byGen, exp, llm) {
    const evo = (run.config && run.config.evolution) || {};
    const population = evo.population || 0;
    const all = [...byGen.values()].flat();
    // design id -> its first evaluated row, to link few-shots (always from earlier generations)
    const rowByDesignId = new Map();
    for (const d of [...all].sort((a, b) => a.generation - b.generation || a.slot - b.slot)) {
      if (d.design_id && !rowByDesignId.has(d.design_id) && (d.status === "evaluated" || d.status === "reused")) rowByDesignId.set(d.design_id, d);
    }
    const shotRow = (f, gen) => {
      const r = rowByDesignId.get(f.design_id);
      return r && r.generation < gen ? r.id : undefined;
    };

    s.head.update(run, (r) =>
      el(
        "div",
        { class: "run-head" },
        el("h1", null, "Run ", el("span", { class: "mono", text: r.name || r.id })),
        el("div", { class: "headline" }, el("span", { id: "run-status", "data-status": r.status }, badge(r.status)), el("span", { class: "big", id: "run-generation", text: `generation ${r.current_generation} / ${r.generations_total}` }), el("span", { class: "big", text: `best ${fmt.num(r.best_fitness)}` })),
        kv([
          ["id", el("span", { class: "mono", text: r.id })],
          ["experiment", r.experiment],
          ["terrain", r.terrain],
          ["generator", r.generator],
          ["controller / preset", `${r.controller} / ${r.preset}`],
          ["seed", String(r.seed)],
          ["population", String(population)],
          ["best fitness", r.best_design != null ? link(designHref(r.best_design), fmt.num(r.best_fitness)) : fmt.num(r.best_fitness), "run-best"],
          ["LLM cost", fmt.usd(r.cost_usd), "run-cost"],
          ["elapsed", fmt.dur(r.elapsed_s)],
          ["created", fmt.time(r.created_at)],
          ["finished", r.finished_at ? fmt.time(r.finished_at) : null],
        ]),
        r.error ? el("p", { class: "error", text: r.error }) : null,
      ),
    );

    // progress per generation
    const genRows = gens.map((g) => {
      const items = byGen.get(g.number) || [];
      return { n: g.number, status: g.status, counts: countStatuses(items) };
    });
    s.gens.update({ genRows, population, total: run.generations_total, p: run.progress }, (d) => {
      const rows = d.genRows.map((g) => {
        const done = DONE_DESIGN.reduce((a, k) => a + (g.counts[k] || 0), 0);
        const parts = Object.entries(g.counts).map(([k, v]) => `${k} ${v}`).join(" · ");
        return el(
          "div",
          { class: "gen-row", "data-generation": g.n, "data-status": g.status },
          el("span", { class: "gen-name", text: `Generation ${g.n}` }),
          progressBar(g.counts, d.population, `${done} / ${d.population} designs done`),
          el("span", { class: "gen-detail muted" }, badge(g.status), " ", parts || "no designs yet"),
        );
      });
      const later = d.total - d.genRows.length;
      return [
        ...rows,
        later > 0 ? el("p", { class: "muted", text: `${later} more generation${later > 1 ? "s" : ""} to go.` }) : null,
        d.p ? el("p", { class: "muted", text: `Evaluations running ${d.p.evaluations_running}, queued ${d.p.evaluations_queued}.` }) : null,
      ];
    });

    // evaluations in flight, per worker
    const open = all.filter((d) => d.evaluation && ["dispatched", "running"].includes(d.evaluation.status));
    const queued = all.filter((d) => d.evaluation && d.evaluation.status === "queued").length;
    const generating = all.filter((d) => d.status === "pending").length;
    s.flight.update({ open: open.map((d) => [d.id, d.slot, d.generation, d.evaluation]), queued, generating }, (d) => {
      const byWorker = new Map();
      for (const [rowId, slotN, gen, ev] of d.open) {
        const w = ev.worker || "(not yet claimed)";
        if (!byWorker.has(w)) byWorker.set(w, []);
        byWorker.get(w).push([rowId, slotN, gen, ev]);
      }
      const blocks = [...byWorker.entries()].sort().map(([w, tasks]) =>
        el(
          "div",
          { class: "worker-block", "data-worker": w },
          el("h3", null, "Worker ", el("span", { class: "mono", text: w }), el("span", { class: "muted", text: ` · ${tasks.length} evaluation${tasks.length > 1 ? "s" : ""}` })),
          tasks.map(([rowId, slotN, gen, ev]) =>
            el("div", { class: "task" }, el("span", { class: "task-name" }, link(designHref(rowId), `design #${rowId}`), ` g${gen}·s${slotN} `, badge(ev.status), ev.attempt > 1 ? ` attempt ${ev.attempt}/${ev.max_attempts}` : ""), ev.status === "running" ? trainingBar(ev.progress) : el("span", { class: "muted", text: "sent to the worker, not started" })),
          ),
        ),
      );
      const notes = [];
      if (d.queued) notes.push(`${d.queued} evaluation${d.queued > 1 ? "s" : ""} waiting for a free GPU slot`);
      if (d.generating) notes.push(`${d.generating} design${d.generating > 1 ? "s" : ""} being generated`);
      return [blocks.length ? blocks : el("p", { class: "muted empty", text: "No evaluation is running." }), notes.length ? el("p", { class: "muted", text: `${notes.join("; ")}.` }) : null];
    });

    // fitness chart
    const series = { max: [], mean: [], best: [] };
    let best = null;
    for (const g of gens) {
      const st = g.stats;
      if (!st) continue;
      for (const v of [st.best_fitness, st.max_fitness]) if (isNum(v) && (best === null || v > best)) best = v;
      series.max.push([g.number, st.max_fitness ?? null]);
      series.mean.push([g.number, st.mean_fitness ?? null]);
      series.best.push([g.number, best]);
    }
    s.chart.update({ series, G: run.generations_total }, (d) => [
      lineChart({
        id: "fitness-svg",
        label: "fitness per generation",
        xLabel: "Generation",
        yLabel: "Fitness",
        xInteger: true,
        xFormat: (x) => String(x),
        xDomain: [1, Math.max(1, d.G)],
        series: [
          { name: "max", cls: "c-max", points: d.series.max },
          { name: "mean", cls: "c-mean", points: d.series.mean },
          { name: "best so far", cls: "c-best dashed", points: d.series.best },
        ],
      }),
      el("p", { class: "muted", text: "Per finished generation: the max and mean fitness of its evaluated designs, and the best fitness found so far in the run." }),
    ]);

    // experiment (runs sharing `experiment`)
    if (exp && exp.runs.length > 1) {
      s.exp.update({ exp, id: run.id, G: run.generations_total }, (d) => {
        const curve = d.exp.curve;
        return [
          lineChart({
            id: "experiment-svg",
            label: "mean best-so-far fitness across seeds",
            xLabel: "Generation",
            yLabel: "Best fitness so far",
            xInteger: true,
            xFormat: (x) => String(x),
            xDomain: [1, Math.max(1, d.G)],
            bands: [{ name: "95% interval of the mean", cls: "c-band", points: curve.map((c) => [c.generation, c.lo, c.hi]) }],
            series: [
              ...d.exp.runs.filter((r) => r.id !== d.id).map((r) => ({ name: `seed ${r.seed}`, legend: "other runs", cls: "c-other", thin: true, points: r.best_so_far })),
              ...d.exp.runs.filter((r) => r.id === d.id).map((r) => ({ name: "this run", cls: "c-this", thin: true, points: r.best_so_far })),
              { name: `mean of ${d.exp.runs.length} runs`, cls: "c-best", points: curve.map((c) => [c.generation, c.mean]) },
            ],
          }),
          el("p", { class: "muted", text: `${d.exp.interval}; n = runs that finished that generation (Student's t, n − 1 degrees of freedom).` }),
          table(
            ["run", "seed", "status", "generation", "best fitness"],
            d.exp.runs.map((r) => [r.id === d.id ? el("strong", { text: "this run" }) : link(runHref(r.id), r.name || r.id.slice(0, 12)), String(r.seed), badge(r.status), `${r.current_generation} / ${r.generations_total}`, fmt.num(r.best_fitness)]),
          ),
        ];
      });
    }

    // top designs: one card per design id, at the mean of its evaluations (more than one
    // where the run drew it again: elite_draws, reevaluate_duplicates), on its first row
    const draws = new Map();
    for (const d of all) {
      if (!isNum(d.fitness) || d.status !== "evaluated") continue;
      const key = d.design_id || `row ${d.id}`;
      if (draws.has(key)) draws.get(key).push(d);
      else draws.set(key, [d]);
    }
    const top = [...draws.values()]
      .map((rows) => {
        const d = rows.reduce((a, b) => (b.id < a.id ? b : a));
        const f = rows.reduce((sum, r) => sum + r.fitness, 0) / rows.length;
        return { id: d.id, g: d.generation, slot: d.slot, f, n: rows.length, pic: d.has_picture, summary: d.plan && d.plan.summary, design_id: d.design_id };
      })
      .sort((a, b) => b.f - a.f || a.id - b.id)
      .slice(0, 8);
    s.top.update(top, (list) =>
      list.length
        ? el(
            "div",
            { class: "cards" },
            list.map((d, i) =>
              el(
                "a",
                { class: "design-card", href: designHref(d.id), "data-row": d.id },
                d.pic ? media("img", { alt: `design ${d.id}`, loading: "lazy", width: 240, height: 180 }, `/v1/designs/${d.id}/picture.png`) : el("div", { class: "no-picture", text: "no picture" }),
                el("div", { class: "card-body" }, el("strong", { text: `#${i + 1} · fitness ${fmt.num(d.f)}${d.n > 1 ? ` (mean of ${d.n})` : ""}` }), el("span", { class: "muted", text: `generation ${d.g} · slot ${d.slot}` }), el("span", { class: "summary", text: d.summary || d.design_id || "" })),
              ),
            ),
          )
        : el("p", { class: "muted empty", text: "No evaluated design yet." }),
    );

    // LLM cost
    const costKey = [run.cost_usd, run.prompt_tokens, run.completion_tokens, run.generator, evo.budget_usd, evo.llm_model, llm];
    s.cost.update(costKey, () => [
      kv([
        ["spent", fmt.usd(run.cost_usd), "cost-total"],
        ["budget", evo.budget_usd != null ? `${fmt.usd(evo.budget_usd)} (${Math.round((100 * run.cost_usd) / evo.budget_usd)}% spent)` : "none"],
        ["model", run.generator === "llm" ? evo.llm_model : `${run.generator} operator (offline, no LLM)`],
        ["prompt tokens", fmt.int(run.prompt_tokens)],
        ["completion tokens", fmt.int(run.completion_tokens)],
      ]),
      llm && llm.generations.length
        ? table(
            ["generation", "model", "calls", "cost", "prompt tokens", "completion tokens", "unpriced", "failed", "mean latency"],
            llm.generations.map((g) => [g.generation == null ? "–" : String(g.generation), el("code", { text: g.model || "?" }), String(g.calls), fmt.usd(g.cost_usd), fmt.int(g.prompt_tokens), fmt.int(g.completion_tokens), String(g.unpriced_calls), String(g.failed_calls), fmt.dur(g.mean_latency_s)]),
            "grid llm-table",
          )
        : el("p", { class: "muted", text: "No LLM calls recorded." }),
    ]);

    // statistics and diversity per generation
    const statRows = gens.filter((g) => g.stats).map((g) => [g.number, g.stats]);
    s.stats.update(statRows, (rows) =>
      rows.length
        ? table(
            ["gen", "proposals", "valid", "invalid", "evaluated", "of them re-measured", "reused", "failed", "max", "mean", "median", "best so far"],
            rows.map(([n, st]) => [String(n), String(st.proposals ?? "–"), String(st.valid ?? "–"), String(st.invalid ?? "–"), String(st.evaluated ?? "–"), String(st.remeasured ?? 0), String(st.reused ?? "–"), String(st.failed ?? "–"), fmt.num(st.max_fitness), fmt.num(st.mean_fitness), fmt.num(st.median_fitness), fmt.num(st.best_fitness)]),
          )
        : el("p", { class: "muted empty", text: "Statistics appear when a generation finishes." }),
    );
    s.diversity.update(statRows.map(([n, st]) => [n, st.diversity]), (rows) => {
      const have = rows.filter(([, dv]) => dv);
      if (!have.length) return el("p", { class: "muted empty", text: "Diversity appears when a generation finishes." });
      const [lastN, last] = have[have.length - 1];
      return [
        table(["gen", "distinct / designs", "mean pairwise distance"], have.map(([n, dv]) => [String(n), `${dv.distinct_ids ?? "–"} / ${dv.designs ?? "–"}`, fmt.num(dv.mean_pairwise_distance)])),
        el("h3", { text: `Generation ${lastN}` }),
        kv([
          ["segments", fmt.hist(last.segments)],
          ["leg pairs", fmt.hist(last.leg_pairs)],
          ["wheels", fmt.hist(last.wheels)],
          ["body joints", fmt.hist(last.body_joints)],
          ["limb joints", fmt.hist(last.limb_joints)],
        ]),
      ];
    });

    // invalid proposals and failed evaluations
    const bad = all
      .filter((d) => d.status === "invalid" || d.status === "failed")
      .map((d) => ({ id: d.id, g: d.generation, slot: d.slot, status: d.status, code: d.status === "invalid" ? d.error_code : d.evaluation && d.evaluation.error_code, msg: d.status === "invalid" ? d.error_message : d.evaluation && d.evaluation.error_message }));
    s.invalid.update(bad, (list) =>
      list.length
        ? table(
            ["design", "gen", "slot", "status", "error", "message"],
            list.map((d) => [link(designHref(d.id), `#${d.id}`), String(d.g), String(d.slot), badge(d.status), el("code", { text: d.code || "–" }), el("td", { class: "wrap error-message", text: d.msg || "" })]),
          )
        : el("p", { class: "muted empty", text: "None so far." }),
    );

    // few-shots
    const shots = gens.map((g) => ({ n: g.number, shots: (g.fewshots || []).map((f) => ({ ...f, row: shotRow(f, g.number) })) }));
    s.fewshots.update(shots, (list) =>
      list.map((g, i) =>
        details(`fewshots-${g.n}`, [`Generation ${g.n}: `, `${g.shots.length} few-shot design${g.shots.length === 1 ? "" : "s"}`], () =>
          g.shots.length
            ? el(
                "div",
                { class: "shots" },
                g.shots.map((f, j) =>
                  el(
                    "div",
                    { class: "shot" },
                    el("h4", null, `Few-shot ${j + 1}`, " · ", f.row != null ? link(designHref(f.row), `design #${f.row}`) : el("span", { class: "muted", text: "initial (random, not evaluated)" }), ` · fitness ${fmt.num(f.fitness)}`),
                    f.reasoning ? el("p", { class: "reasoning", text: f.reasoning }) : null,
                    pre(f.design_text),
                  ),
                ),
              )
            : el("p", { class: "muted", text: "Zero-shot: no examples." }),
          i === list.length - 1,
        ),
      ),
    );

    s.config.update(run.config, (c) => details("config", "RunConfig (as stored with the run)", () => pre(JSON.stringify(c, null, 2))));
  }

  // ------------------------------------------------------------------ the design page

  async function designPage(app, seconds) {
    const id = app.dataset.designId;
    const status = el("p", { class: "poll", id: "poll-status" });
    const s = { head: slot("design-head"), body: slot("design-body"), lineage: slot("lineage"), prompt: slot("prompt") };
    app.replaceChildren(s.head, status, s.body, section("Lineage: the few-shot designs it was proposed from", "lineage-section", s.lineage), section("Prompt and reply", "prompt-section", s.prompt));
    let lineage = null;
    let run = null;
    async function refresh() {
      const d = await api(`/v1/designs/${encodeURIComponent(id)}`);
      if (!run) run = await api(`/v1/runs/${encodeURIComponent(d.run_id)}`).catch(() => null);
      if (!lineage) lineage = await api(`/dashboard/api/designs/${encodeURIComponent(id)}/lineage`).catch(() => ({ parents: [] }));
      renderDesign(s, d, run, lineage);
      const done = DONE_DESIGN.includes(d.status) && !(d.evaluation && ["queued", "dispatched", "running"].includes(d.evaluation.status));
      if (done) {
        status.dataset.state = "stopped";
        status.textContent = `Design ${d.status}: not polling.`;
      }
      return done;
    }
    poll(refresh, seconds, status, `Live: polling every ${seconds} s until the design is evaluated.`);
  }

  // How many rollouts ran the whole episode: eq. 2 scores each over its own length and a
  // fall ends one, so a fitness whose rollouts mostly ended early may be a fall's speed.
  function rolloutLengths(ro, config) {
    const episode = config.episode_length;
    if (!isNum(episode) || !ro.lengths || !ro.lengths.length) return null;
    const full = ro.lengths.filter((n) => n >= episode).length;
    const out = [el("p", { id: "rollout-lengths", class: "muted", text: `${full} of ${ro.lengths.length} rollouts ran the whole episode (${episode} steps).` })];
    if (2 * full < ro.lengths.length && (config.fitness_per || "rollout") === "rollout") {
      out.push(el("p", { id: "fall-note", class: "warn", text: "Most rollouts ended early (a fall ends one), and eq. 2 scores each over its own length, so this fitness may be the speed of a fall. A run scored per episode (sim_overrides.fitness_per = \"episode\") counts the distance over the whole episode, and \"survival\" also weighs it by the share of the episode each rollout lasted." }));
    }
    return out;
  }

  function renderDesign(s, d, run, lineage) {
    s.head.update({ d: [d.id, d.status, d.fitness, d.generation, d.slot, d.design_id, d.reused_from], run: run && [run.id, run.name, run.terrain] }, () =>
      el(
        "div",
        { class: "run-head" },
        el("h1", null, `Design #${d.id}`),
        el("div", { class: "headline" }, badge(d.status), el("span", { class: "big", id: "design-fitness", text: `fitness ${fmt.num(d.fitness)}` })),
        kv([
          ["run", link(runHref(d.run_id), run ? run.name || d.run_id.slice(0, 12) : d.run_id.slice(0, 12))],
          ["terrain", run && run.terrain],
          ["generation · slot", `${d.generation} · ${d.slot}`],
          ["design id", d.design_id ? el("span", { class: "mono", text: d.design_id }) : "–"],
          ["reused from", d.reused_from != null ? link(designHref(d.reused_from), `design #${d.reused_from}`) : null],
          ["summary", d.plan && d.plan.summary],
        ]),
      ),
    );

    const ev = d.evaluation;
    const result = (ev && ev.result) || {};
    s.body.update({ d: { ...d, prompt: null, raw_reply: null } }, () => {
      const shown = [];
      if (d.has_picture) shown.push(el("figure", { class: "picture" }, media("img", { id: "design-picture", alt: `picture of design ${d.id}` }, `/v1/designs/${d.id}/picture.png`)));
      if (d.has_video) shown.push(el("figure", { class: "picture" }, media("video", { id: "design-video", controls: true, preload: "metadata" }, `/v1/designs/${d.id}/video.mp4`)));
      if (!shown.length) shown.push(el("div", { class: "no-picture big-picture", text: d.design_id ? "no picture rendered" : "invalid design: nothing to show" }));
      const xml = safeUrl(d.xml_url);
      const design = section(
        "Design",
        "design-section",
        el("div", { class: "media" }, shown),
        xml ? el("p", null, download({ id: "xml-link", class: "button", text: "Download MuJoCo XML" }, xml, `design-${d.id}.xml`)) : null,
        d.error_code ? el("p", { class: "error" }, el("code", { text: d.error_code }), " ", el("span", { class: "error-message", text: d.error_message || "" })) : null,
        el("h3", { text: "Design text" }),
        pre(d.text || "(no design text)", "code design-text"),
        el("h3", { text: "Reasoning" }),
        el("p", { class: "reasoning", id: "design-reasoning", text: d.reasoning || "(none)" }),
      );
      const evalBits = [];
      if (ev) {
        evalBits.push(
          kv([
            ["status", badge(ev.status)],
            ["attempt", `${ev.attempt} / ${ev.max_attempts}`],
            ["worker", ev.worker || "–"],
            ["device", ev.device || result.device || "–"],
            ["batch", isNum(result.batch_size) ? `${result.batch_size} design(s) in one program; its times are the batch's` : null],
            ["fitness", fmt.num(ev.fitness, 4)],
            ["error", ev.error_code ? `${ev.error_code}: ${ev.error_message || ""}` : null],
            ["training time", result.timings && isNum(result.timings.train_s) ? fmt.dur(result.timings.train_s) : null],
            ["total time", result.timings && isNum(result.timings.total_s) ? fmt.dur(result.timings.total_s) : null],
          ]),
        );
        if (ev.status === "running") evalBits.push(trainingBar(ev.progress));
        if (result.failure) evalBits.push(el("p", { class: "error", text: `${result.failure.code} (${result.failure.phase}): ${result.failure.message}` }));
        if (ev.history && ev.history.length) evalBits.push(el("p", { class: "muted", text: `Attempts: ${ev.history.map((h) => `#${h.attempt} ${h.worker || "?"} ${h.outcome}`).join(", ")}` }));
      } else evalBits.push(el("p", { class: "muted", text: d.status === "reused" ? "Not evaluated again: the same design was evaluated earlier in this run." : "No evaluation." }));
      const curve = (result.training_curve || []).map((p) => [p[0], p[1]]);
      const ro = result.rollouts;
      const evaluation = section(
        "Evaluation",
        "evaluation-section",
        evalBits,
        el("h3", { text: "Training curve" }),
        curve.length ? lineChart({ id: "training-svg", label: "training curve", xLabel: "Environment steps", yLabel: "Eval episode return", series: [{ name: "eval return", cls: "c-best", points: curve }] }) : el("p", { class: "muted empty", text: "No training curve recorded." }),
        el("h3", { text: "Fitness per rollout" }),
        ro && ro.averages && ro.averages.length
          ? [
              barChart(ro.averages, { id: "rollouts-svg", xLabel: "Rollout", yLabel: "average reward per step" }),
              table(["rollout", "length (steps)", "average reward / step"], ro.averages.map((a, i) => [String(i + 1), fmt.int(ro.lengths && ro.lengths[i]), fmt.num(a, 4)]), "grid rollouts"),
              el("p", { class: "muted", text: `Fitness is the mean over finite rollouts; std ${fmt.num(ro.std, 4)}, min ${fmt.num(ro.min, 4)}, max ${fmt.num(ro.max, 4)}, diverged ${ro.nonfinite ?? 0}.` }),
              rolloutLengths(ro, result.config || {}),
            ]
          : el("p", { class: "muted empty", text: "No rollouts recorded." }),
      );
      return [design, evaluation];
    });

    s.lineage.update(lineage, (l) => {
      const parents = (l && l.parents) || [];
      if (!parents.length) return el("p", { class: "muted empty", text: "No few-shot parents (zero-shot, or the generation's few-shots were not stored)." });
      return el(
        "div",
        { class: "shots" },
        parents.map((p, i) =>
          el(
            "div",
            { class: "shot parent", "data-row": p.row ?? "" },
            el("h4", null, `Parent ${i + 1} · `, p.row != null ? link(designHref(p.row), `design #${p.row}`) : el("span", { class: "muted", text: "initial random design (no row)" }), p.generation != null ? ` · generation ${p.generation}` : "", ` · fitness ${fmt.num(p.fitness)}`),
            p.has_picture ? media("img", { class: "thumb", alt: `design ${p.row}`, width: 160, height: 120, loading: "lazy" }, `/v1/designs/${p.row}/picture.png`) : null,
            p.reasoning ? el("p", { class: "reasoning", text: p.reasoning }) : null,
            details(`parent-${i}`, "design text", () => pre(p.design_text || "")),
          ),
        ),
      );
    });

    s.prompt.update([d.prompt, d.raw_reply], ([prompt, raw]) => {
      const bits = [];
      if (prompt && Array.isArray(prompt.messages)) {
        bits.push(el("p", { class: "muted", text: `Prompt template ${prompt.version || "?"}, hash ${prompt.hash || "?"}, ${prompt.messages.length} messages.` }));
        prompt.messages.forEach((m, i) => bits.push(details(`msg-${i}`, [el("strong", { text: m.role }), ` message (${(m.content || "").length} characters)`], () => pre(m.content, "code prompt-message"), m.role !== "system")));
      } else bits.push(el("p", { class: "muted", text: "No prompt: this design came from an offline operator (mutation or random), not an LLM." }));
      if (raw) bits.push(details("raw-reply", "Raw LLM reply", () => pre(raw)));
      return bits;
    });
  }

  // ------------------------------------------------------------------ the workers page

  async function workersPage(app, seconds) {
    const status = el("p", { class: "poll", id: "poll-status" });
    const list = slot("workers-table");
    app.replaceChildren(el("h1", { text: "Workers" }), status, section("Workers", "workers", list));
    async function refresh() {
      const workers = await api("/v1/workers");
      list.update(workers, (ws) => {
        if (!ws.length) return el("p", { class: "muted empty", text: "No worker has registered." });
        const gpu = ws.filter((w) => w.kind === "gpu" && w.status !== "offline");
        const slots = gpu.reduce((a, w) => a + w.slots, 0);
        const busy = gpu.reduce((a, w) => a + w.current_tasks.length, 0);
        return [
          el("p", { class: "muted", id: "workers-summary", text: `${gpu.length} GPU worker${gpu.length === 1 ? "" : "s"} online or draining, ${busy} of ${slots} slots busy.` }),
          table(
            ["worker", "kind", "queue", "status", "slots", "heartbeat age", "device / host", "current tasks"],
            ws.map((w) => [
              el("span", { class: "mono", text: w.name }),
              w.kind,
              el("code", { text: w.queue }),
              badge(w.status),
              `${w.current_tasks.length} / ${w.slots}`,
              el("span", { class: w.heartbeat_age_s > 60 ? "stale" : w.heartbeat_age_s > 30 ? "late" : "", text: fmt.dur(w.heartbeat_age_s) }),
              `${w.device || "–"} / ${w.host || "–"}`,
              w.current_tasks.length
                ? el(
                    "div",
                    { class: "tasks" },
                    w.current_tasks.map((t) =>
                      el("div", { class: "task" }, el("span", { class: "task-name" }, `evaluation ${t.evaluation} · `, link(runHref(t.run_id), `run ${String(t.run_id).slice(0, 8)}`), ` · attempt ${t.attempt} `, badge(t.status)), t.status === "running" ? trainingBar(t.progress) : null),
                    ),
                  )
                : el("span", { class: "muted", text: "idle" }),
            ]),
          ),
        ];
      });
      return false;
    }
    poll(refresh, seconds, status, `Refreshing every ${seconds} s.`);
  }

  // ------------------------------------------------------------------ start

  function start() {
    const app = document.getElementById("app");
    if (!app) return;
    const seconds = parseFloat(app.dataset.pollS) || 2;
    const pages = { runs: runsPage, run: runPage, design: designPage, workers: workersPage };
    const page = pages[app.dataset.page];
    if (page) page(app, seconds);
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
