// Operator page of `pickpoint serve` (docs/serve.md). Plain browser JavaScript, no build step,
// no third-party code. Talks to the service's /v1 API only:
//   POST /v1/perceive, GET /v1/frames/{id}/overlay.png, GET|PUT /v1/settings, GET /v1/models,
//   POST /v1/session/start|stop, GET /v1/session, WS /v1/stream.
// With a token configured, every request carries "Authorization: Bearer <token>"; the WebSocket,
// which cannot set headers from a browser, passes it as the query parameter ?access_token=
// (the name RFC 6750 §2.3 gives it).
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);
  const state = { token: "", lastFrameId: null, overlayUrl: null, ws: null, wsRetry: 1000,
                  settings: null };
  window.pickpoint = state; // for debugging in the browser console

  // ---- token --------------------------------------------------------------------------------
  function readToken() {
    const m = /(?:^|[#&])token=([^&]*)/.exec(location.hash || "");
    if (m) {
      state.token = decodeURIComponent(m[1]);
      try { sessionStorage.setItem("pickpoint-token", state.token); } catch (e) { /* private mode */ }
      // keep the token out of the address bar (and out of screenshots)
      history.replaceState(null, "", location.pathname + location.search);
    } else {
      try { state.token = sessionStorage.getItem("pickpoint-token") || ""; } catch (e) { state.token = ""; }
    }
  }

  function authHeaders() {
    return state.token ? { Authorization: "Bearer " + state.token } : {};
  }

  // ---- API ----------------------------------------------------------------------------------
  function errorText(status, body) {
    if (body && body.error && body.error.message) return body.error.message;
    if (body && Array.isArray(body.detail)) {
      return body.detail.map((d) => (d.loc ? d.loc.join(".") + ": " : "") + d.msg).join("; ");
    }
    if (body && typeof body.detail === "string") return body.detail;
    return "HTTP " + status;
  }

  async function api(method, path, body) {
    const opts = { method, headers: authHeaders() };
    if (body instanceof FormData) {
      opts.body = body;
    } else if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    const res = await fetch(path, opts);
    let data = null;
    const text = await res.text();
    if (text) {
      try { data = JSON.parse(text); } catch (e) { data = null; }
    }
    if (!res.ok) {
      const err = new Error(errorText(res.status, data));
      err.status = res.status;
      if (res.status === 401 || res.status === 403) err.message += " (enter the access token under Settings)";
      throw err;
    }
    return data;
  }

  // ---- formatting ---------------------------------------------------------------------------
  const fmt = (v, digits) => (typeof v === "number" && isFinite(v) ? v.toFixed(digits) : "–");

  function primaryPoint(result, target) {
    const pts = target.points || {};
    const name = result.primary_point || Object.keys(pts)[0];
    return (name && pts[name]) || null;
  }

  function setText(id, text) { $(id).textContent = text; }

  const plural = (n, word) => n + " " + word + (n === 1 ? "" : "s");

  // ---- rendering a result -------------------------------------------------------------------
  function renderTargets(result) {
    const body = $("targets-body");
    body.replaceChildren();
    const targets = (result && result.targets) || [];
    // ordered targets first (0, 1, ...), then the others (order -1) by confidence
    const rows = targets.map((t, i) => ({ t, i })).sort((a, b) => {
      const oa = a.t.order >= 0 ? a.t.order : Infinity;
      const ob = b.t.order >= 0 ? b.t.order : Infinity;
      return oa - ob || (b.t.confidence || 0) - (a.t.confidence || 0);
    });
    for (const { t, i } of rows) {
      const tr = document.createElement("tr");
      tr.setAttribute("data-testid", "target-row");
      tr.dataset.index = String(i);
      if (t.pickable) tr.classList.add("pickable");
      const p = primaryPoint(result, t);
      const xyz = (p && p.xyz_base) || [null, null, null];
      const cells = [
        t.order >= 0 ? String(t.order + 1) : "–",
        t.class_name + (t.pickable ? " ✓" : ""),
        fmt(t.confidence, 2),
        fmt(xyz[0], 3), fmt(xyz[1], 3), fmt(xyz[2], 3),
        fmt(t.distance_m, 3),
      ];
      for (const c of cells) {
        const td = document.createElement("td");
        td.textContent = c;
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
    setText("target-count", String(targets.length));
  }

  function frameCounts(result) {
    if (result && result.counts && Object.keys(result.counts).length) return result.counts;
    const c = {};
    for (const t of (result && result.targets) || []) c[t.class_name] = (c[t.class_name] || 0) + 1;
    return c;
  }

  function renderYield(result, tally) {
    const frame = frameCounts(result);
    const session = tally || {};
    const names = Array.from(new Set([...Object.keys(frame), ...Object.keys(session)])).sort();
    const body = $("yield-body");
    body.replaceChildren();
    if (!names.length) {
      const tr = document.createElement("tr");
      const td = document.createElement("td");
      td.colSpan = 3;
      td.textContent = "nothing counted yet";
      tr.appendChild(td);
      body.appendChild(tr);
      return;
    }
    for (const name of names) {
      const tr = document.createElement("tr");
      tr.setAttribute("data-testid", "yield-row");
      for (const c of [name, frame[name] ?? 0, session[name] ?? "–"]) {
        const td = document.createElement("td");
        td.textContent = String(c);
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
  }

  function renderObstacles(msg) {
    const r = msg.result || {};
    const o = msg.obstacles ?? r.obstacles ?? r.obstacle ?? null;
    const el = $("obstacle-status");
    el.className = "zone";
    if (o === null || o === undefined) {
      el.textContent = "n/a";
      return;
    }
    if (typeof o === "string") {
      el.textContent = o;
      el.classList.add("zone-" + o);
      return;
    }
    const zone = o.zone || "unknown";
    const parts = [zone];
    if (o.command) parts.push("→ " + o.command);
    if (o.reason) parts.push("(" + o.reason + ")");
    el.textContent = parts.join(" ");
    el.classList.add("zone-" + zone);
  }

  async function showOverlay(url, result) {
    const img = $("overlay-image");
    const canvas = $("overlay-canvas");
    try {
      const res = await fetch(url, { headers: authHeaders() });
      if (!res.ok) throw new Error("HTTP " + res.status);
      const blob = await res.blob();
      if (state.overlayUrl) URL.revokeObjectURL(state.overlayUrl);
      state.overlayUrl = URL.createObjectURL(blob);
      img.src = state.overlayUrl;
      img.hidden = false;
      canvas.hidden = true;
    } catch (e) {
      drawResult(result); // no overlay image: draw the boxes and points ourselves
    }
    $("overlay-placeholder").hidden = true;
  }

  function drawResult(result) {
    const img = $("overlay-image");
    const canvas = $("overlay-canvas");
    const [w, h] = (result && result.image_size) || [640, 480];
    canvas.width = w;
    canvas.height = h;
    const g = canvas.getContext("2d");
    g.fillStyle = "#ffffff";
    g.fillRect(0, 0, w, h);
    g.lineWidth = 3;
    g.font = "bold 20px sans-serif";
    for (const t of (result && result.targets) || []) {
      const [x1, y1, x2, y2] = t.xyxy;
      g.strokeStyle = t.pickable ? "#006400" : "#8b0000";
      g.strokeRect(x1, y1, x2 - x1, y2 - y1);
      g.fillStyle = g.strokeStyle;
      g.fillText(t.order >= 0 ? String(t.order + 1) : "·", x1 + 4, y1 + 22);
      for (const p of Object.values(t.points || {})) {
        if (!p || !p.xy) continue;
        g.beginPath();
        g.arc(p.xy[0], p.xy[1], 6, 0, 2 * Math.PI);
        g.fill();
      }
    }
    img.hidden = true;
    canvas.hidden = false;
  }

  function render(msg) {
    if (!msg || !msg.result) return;
    state.lastFrameId = msg.frame_id;
    setText("frame-id", msg.frame_id ? "frame " + msg.frame_id : "");
    renderTargets(msg.result);
    renderYield(msg.result, msg.tally);
    renderObstacles(msg);
    const url = msg.overlay_url || (msg.frame_id ? "/v1/frames/" + encodeURIComponent(msg.frame_id) + "/overlay.png" : null);
    if (url) showOverlay(url, msg.result); else drawResult(msg.result);
  }

  // ---- session ------------------------------------------------------------------------------
  function renderSession(s) {
    const active = !!s.active;
    const el = $("session-state");
    el.textContent = active ? "active" : "stopped";
    el.dataset.active = String(active);
    document.body.classList.toggle("running", active);
    setText("session-frames", String(s.frames ?? 0));
    setText("session-targets", String(s.targets ?? 0));
    const sc = s.success || {};
    const success = sc.attempts
      ? sc.successes + " / " + sc.attempts + " (" + Math.round(100 * (sc.rate ?? sc.successes / sc.attempts)) + " %)"
      : "n/a";
    setText("session-success", success);
    setText("status-line",
      (active ? "Session active" : "No session running") +
      " · " + plural(s.frames ?? 0, "frame") + " · " + plural(s.targets ?? 0, "target") +
      " · success " + success);
  }

  async function refreshSession() {
    try {
      renderSession(await api("GET", "/v1/session"));
      setText("session-error", "");
    } catch (e) {
      setText("status-line", "Service: " + e.message);
    }
  }

  async function sessionCommand(which) {
    setText("session-error", "");
    try {
      const s = await api("POST", "/v1/session/" + which);
      if (s && typeof s.active === "boolean") renderSession(s);
      await refreshSession();
    } catch (e) {
      setText("session-error", which + ": " + e.message);
    }
  }

  // ---- settings -----------------------------------------------------------------------------
  function ensureOption(select, value) {
    if (value === null || value === undefined) return;
    if (![...select.options].some((o) => o.value === value)) {
      const o = document.createElement("option");
      o.value = o.textContent = value;
      select.appendChild(o);
    }
  }

  // where the method's final threshold ("conf") comes from (GET /v1/settings conf_source)
  const CONF_SOURCES = {
    model: "the model's own, calibrated",
    method_options: "set here (the model's own is overridden)",
    conf: "the model has none of its own",
  };

  function fillSettings(s) {
    s = (s && s.settings) || s || {};
    state.settings = s;
    const wd = s.working_distance_m || [];
    if (wd.length === 2) {
      $("setting-wd-lo").value = wd[0];
      $("setting-wd-hi").value = wd[1];
    }
    if (s.conf !== undefined) $("setting-conf").value = s.conf;
    setText("setting-conf-source", CONF_SOURCES[s.conf_source] || "");
    $("settings-conf-model").disabled = s.conf_source !== "method_options";
    ensureOption($("setting-method"), s.method);
    $("setting-method").value = s.method || "";
    ensureOption($("setting-ordering"), s.ordering);
    if (s.ordering) $("setting-ordering").value = s.ordering;
  }

  async function loadSettings() {
    try {
      fillSettings(await api("GET", "/v1/settings"));
      setText("settings-error", "");
    } catch (e) {
      setText("settings-error", e.message);
    }
  }

  async function loadModels() {
    // the method and ordering lists come from the service when it publishes them
    try {
      const m = await api("GET", "/v1/models");
      for (const name of (m && m.methods) || []) ensureOption($("setting-method"), typeof name === "string" ? name : name.name);
      for (const name of (m && m.orderings) || []) ensureOption($("setting-ordering"), name);
    } catch (e) { /* the built-in lists stay */ }
  }

  function numberOrRaw(v) {
    const n = Number(v);
    return v.trim() !== "" && isFinite(n) ? n : v; // a non-number goes to the service, which says why
  }

  async function saveSettings(ev) {
    ev.preventDefault();
    const body = {
      working_distance_m: [numberOrRaw($("setting-wd-lo").value), numberOrRaw($("setting-wd-hi").value)],
      method: $("setting-method").value || null,
      ordering: $("setting-ordering").value,
    };
    // conf only when edited: sending the shown value back would turn the model's own
    // threshold into an override (and carry it to a newly chosen method)
    const conf = numberOrRaw($("setting-conf").value);
    if (!state.settings || conf !== state.settings.conf) body.conf = conf;
    await putSettings(body);
  }

  async function putSettings(body) {
    setText("settings-message", "");
    setText("settings-error", "");
    try {
      const s = await api("PUT", "/v1/settings", body);
      if (s) fillSettings(s);
      setText("settings-message", "Saved at " + new Date().toLocaleTimeString());
    } catch (e) {
      setText("settings-error", e.message);
    }
  }

  // ---- upload -------------------------------------------------------------------------------
  async function upload(ev) {
    ev.preventDefault();
    setText("upload-message", "");
    setText("upload-error", "");
    const color = $("upload-color").files[0];
    const depth = $("upload-depth").files[0];
    if (!color) {
      setText("upload-error", "Choose a colour image (or a 4-channel RGB-D PNG) first.");
      return;
    }
    const rgbd = $("upload-rgbd").checked;
    if (rgbd && depth) {
      setText("upload-error", "A 4-channel RGB-D PNG carries its own depth: clear the depth file or untick the box.");
      return;
    }
    const fd = new FormData();
    fd.append(rgbd ? "rgbd" : "color", color, color.name);
    if (depth) fd.append("depth", depth, depth.name);
    setText("upload-message", "Processing " + color.name + "…");
    try {
      const msg = await api("POST", "/v1/perceive", fd);
      render(msg);
      const n = (msg.result.targets || []).length;
      setText("upload-message", color.name + ": " + plural(n, "target"));
      refreshSession();
    } catch (e) {
      setText("upload-message", "");
      setText("upload-error", color.name + ": " + e.message);
    }
  }

  // ---- stream -------------------------------------------------------------------------------
  function connectStream() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const q = state.token ? "?access_token=" + encodeURIComponent(state.token) : "";
    let ws;
    try {
      ws = new WebSocket(proto + "//" + location.host + "/v1/stream" + q);
    } catch (e) {
      setText("stream-status", "stream: unavailable");
      return;
    }
    state.ws = ws;
    ws.onopen = () => { state.wsRetry = 1000; setText("stream-status", "stream: live"); };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.frame_id && msg.frame_id === state.lastFrameId) return;
      render(msg);
      setText("stream-status", "stream: live" + (msg.dropped ? " · dropped " + msg.dropped : ""));
    };
    ws.onclose = () => {
      setText("stream-status", "stream: reconnecting");
      setTimeout(connectStream, state.wsRetry);
      state.wsRetry = Math.min(state.wsRetry * 2, 15000);
    };
  }

  // ---- wiring -------------------------------------------------------------------------------
  function init() {
    readToken();
    $("token-input").value = state.token;
    $("session-start").addEventListener("click", () => sessionCommand("start"));
    $("session-stop").addEventListener("click", () => sessionCommand("stop"));
    $("settings-toggle").addEventListener("click", () => {
      const panel = $("settings-panel");
      panel.hidden = !panel.hidden;
      $("settings-toggle").setAttribute("aria-expanded", String(!panel.hidden));
      if (!panel.hidden) loadSettings();
    });
    $("settings-form").addEventListener("submit", saveSettings);
    $("settings-reload").addEventListener("click", loadSettings);
    $("settings-conf-model").addEventListener("click", () => putSettings({ conf: "model" }));
    $("token-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      state.token = $("token-input").value.trim();
      try { sessionStorage.setItem("pickpoint-token", state.token); } catch (e) { /* ignore */ }
      if (state.ws) state.ws.close();
      refreshSession();
      loadSettings();
    });
    $("upload-form").addEventListener("submit", upload);
    renderYield(null, null);
    loadModels();
    loadSettings();
    refreshSession();
    setInterval(refreshSession, 3000);
    connectStream();
  }

  document.addEventListener("DOMContentLoaded", init);
})();
