// feetslam pages: forms, the live job progress bar, the zoomable hexagon map and lazy images.
// Plain JavaScript, no build step and no external library.
"use strict";

const POLL_MS = 500;
// not finished: "waiting" is a Turbo FeetSLAM job whose child jobs (its FootSLAM runs) are running
const ACTIVE = ["queued", "running", "waiting"];
const LOGIN = "/login";
const SESSION = "/v1/session";

// The one place where the pages talk to the server. The access key travels in the HttpOnly cookie set
// by POST /v1/session; a 401 from the API (no key, revoked key) sends the browser to the login page,
// which brings it back here. Errors carry the HTTP status in `status`.
async function request(path, options = {}) {
  const opts = Object.assign({ credentials: "same-origin" }, options);
  opts.headers = Object.assign({}, options.headers || {});
  const response = await fetch(path, opts);
  if (!response.ok) {
    if (response.status === 401 && path.startsWith("/v1/") && !path.startsWith(SESSION)) {
      location.assign(loginUrl());
    }
    let detail = `${response.status} ${response.statusText}`;
    try {
      const problem = await response.json();
      if (problem && problem.detail) detail = problem.detail;
    } catch (e) {
      // not a problem+json body: keep the status line
    }
    const error = new Error(detail);
    error.status = response.status;
    throw error;
  }
  return response;
}

function loginUrl() {
  return `${LOGIN}?next=${encodeURIComponent(location.pathname + location.search + location.hash)}`;
}

// Where to go after logging in: a path of this site only: "/x", never "//host" or "/\\host", and no
// control characters (the URL parser drops tabs and newlines, so "/\t/host" would be "//host").
function safeNext(next) {
  const ok = typeof next === "string" && /^\/(?![\/\\])/.test(next) && !/[\u0000-\u001f\u007f]/.test(next);
  return ok ? next : "/";
}

async function api(path, options) {
  const response = await request(path, options);
  return response.status === 204 ? null : response.json();
}

function postJson(path, body) {
  return api(path, {
    method: "POST",
    headers: { "content-type": "application/json" },
    body: JSON.stringify(body),
  });
}

function flash(message, kind = "error") {
  const box = document.getElementById("flash");
  if (!box) return;
  box.textContent = message;
  box.className = kind;
  box.hidden = false;
}

// -- forms ----------------------------------------------------------------------------------------
function stepList(text) {
  return (text || "").split(/[\s,]+/).filter((s) => s !== "").map((s) => Number.parseInt(s, 10));
}

const ACTIONS = {
  async login(form) {
    const key = form.elements.key.value.trim();
    try {
      await request(SESSION, {
        method: "POST",
        headers: { "content-type": "application/json" },
        body: JSON.stringify({ key }),
      });
    } catch (err) {
      if (err.status === 401) throw new Error("not a valid key");
      throw err;
    }
    location.assign(safeNext(new URLSearchParams(location.search).get("next")));
  },
  async "create-site"(form) {
    const site = await postJson("/v1/sites", {
      name: form.elements.name.value,
      description: form.elements.description.value,
    });
    location.assign(`/sites/${site.id}`);
  },
  async "upload-walk"(form) {
    const body = new FormData(form);
    body.append("site_id", form.dataset.siteId);
    if (!body.get("name")) body.delete("name");
    if (!body.get("columns")) body.delete("columns");
    if (!body.get("rate_hz")) body.delete("rate_hz");
    // the ZUPT settings filled in travel as one JSON object (imu_params); empty ones keep the default
    const zupt = {};
    for (const el of form.querySelectorAll("[name^='zupt.']")) {
      body.delete(el.name);
      const key = el.name.slice("zupt.".length);
      if (el.tagName === "SELECT") {
        if (el.value !== el.querySelector("option[selected]")?.value) zupt[key] = el.value;
      } else if (el.value !== "") {
        zupt[key] = Number(el.value);
      }
    }
    if (body.get("format") === "imu" && Object.keys(zupt).length) body.append("imu_params", JSON.stringify(zupt));
    const walk = await api("/v1/walks", { method: "POST", body });
    location.assign(`/sites/${walk.site_id}?uploaded=${walk.id}#walk-${walk.id}`);
  },
  async "upload-map"(form) {
    const body = new FormData(form);
    if (!body.get("site_id")) body.delete("site_id");
    const map = await api("/v1/maps", { method: "POST", body });
    location.assign(`/maps/${map.id}`);
  },
  async "run-footslam"(form) {
    const params = { n_particles: Number.parseInt(form.elements.n_particles.value, 10) };
    const snaps = stepList(form.elements.snapshot_steps.value);
    if (snaps.length) params.snapshot_steps = snaps;
    const job = await postJson("/v1/jobs", {
      kind: "footslam",
      walk_id: Number.parseInt(form.dataset.walkId, 10),
      seed: Number.parseInt(form.elements.seed.value || "0", 10),
      params,
    });
    location.assign(`/jobs/${job.id}`);
  },
  async "run-turbo"(form) {
    const walkIds = Array.from(form.querySelectorAll("input[name=walk_ids]:checked")).map((c) => Number(c.value));
    const job = await postJson("/v1/jobs", {
      kind: "turbo_feetslam",
      walk_ids: walkIds,
      seed: Number.parseInt(form.elements.seed.value || "0", 10),
      params: {
        rounds: Number.parseInt(form.elements.rounds.value, 10),
        rotation_step_deg: Number(form.elements.rotation_step_deg.value),
        footslam: { n_particles: Number.parseInt(form.elements.n_particles.value, 10) },
      },
    });
    location.assign(`/jobs/${job.id}`);
  },
  async "run-align"(form) {
    const job = await postJson("/v1/jobs", {
      kind: "align",
      map_id: Number(form.elements.map_id.value),
      reference_map_id: Number(form.elements.reference_map_id.value),
      params: {
        metric: form.elements.metric.value,
        rotation_step_deg: Number(form.elements.rotation_step_deg.value),
        max_shift_m: Number(form.elements.max_shift_m.value),
      },
    });
    location.assign(`/jobs/${job.id}`);
  },
};

// the buttons outside forms, by their data-action
const BUTTONS = {
  async logout() {
    await api(SESSION, { method: "DELETE" });
    location.assign(LOGIN);
  },
  async "rebuild-site-map"(button) {
    const job = await postJson(`/v1/sites/${button.dataset.siteId}/map/rebuild`, {});
    location.assign(`/jobs/${job.id}`);
  },
  async "join-site-map"(button) {
    const queued = await postJson(`/v1/sites/${button.dataset.siteId}/map/join`, {});
    flash(`${queued.contribution_ids.length} contributions queued to join`, "info");
  },
  async "cancel-job"(button) {
    await api(`/v1/jobs/${button.dataset.jobId}/cancel`, { method: "POST" });
    flash("cancel requested", "info");
  },
};

function initForms(root) {
  for (const form of root.querySelectorAll("form[data-action]")) {
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      const button = form.querySelector("button[type=submit]");
      if (button) button.disabled = true;
      try {
        await ACTIONS[form.dataset.action](form);
      } catch (err) {
        flash(err.message);
        if (button) button.disabled = false;
      }
    });
  }
  // a button runs its action once at a time; a failed action says why and lets it be pressed again
  for (const button of root.querySelectorAll("button[data-action]")) {
    const action = BUTTONS[button.dataset.action];
    if (!action) continue;
    button.addEventListener("click", async () => {
      button.disabled = true;
      try {
        await action(button);
      } catch (err) {
        flash(err.message);
        button.disabled = false;
      }
    });
  }
}

// -- job progress ---------------------------------------------------------------------------------
function showProgress(head, job) {
  const bar = head.querySelector(".progress");
  const pct = Math.round(job.progress * 100);
  bar.dataset.progress = String(job.progress);
  bar.setAttribute("aria-valuenow", String(pct));
  bar.className = `progress status-${job.status}`;
  bar.querySelector(".bar").style.width = `${(job.progress * 100).toFixed(1)}%`;
  head.querySelector(".pct").textContent = `${pct}%`;
  const status = head.querySelector("[data-role=status]");
  status.textContent = job.status;
  status.className = `status status-${job.status}`;
  head.querySelector("[data-role=message]").textContent = job.message;
  head.dataset.status = job.status;
}

function initJob(head) {
  if (!ACTIVE.includes(head.dataset.status)) return;
  const id = head.dataset.jobId;
  const tick = async () => {
    let job;
    try {
      job = await api(`/v1/jobs/${id}`);
    } catch (err) {
      setTimeout(tick, 4 * POLL_MS);
      return;
    }
    showProgress(head, job);
    if (ACTIVE.includes(job.status)) {
      setTimeout(tick, POLL_MS);
      return;
    }
    const cancel = head.querySelector("button[data-action=cancel-job]");
    if (cancel) cancel.remove();
    const target = document.getElementById("job-results");
    const units = target.dataset.units || "bits";
    try {
      const response = await request(`/jobs/${id}/results?units=${units}`);
      target.innerHTML = await response.text();
      initAll(target);
      target.dataset.loaded = job.status;
    } catch (err) {
      flash(`the job has ${job.status}, but its results could not be loaded (${err.message}); reload the page`);
    }
  };
  setTimeout(tick, POLL_MS);
}

// -- the hexagon map: zoom (wheel, buttons), pan (drag), hover box, shading switch ---------------------
const EDGE_NAMES = ["0 deg", "60 deg", "120 deg", "180 deg", "240 deg", "300 deg"];

function hexTipText(path, units) {
  const d = path.dataset;
  const counts = (d.c || "").split(" ").map(Number);
  const lines = [`hexagon (q, r) = (${d.q}, ${d.r})`];
  if (counts.length === 6) {
    const total = counts.reduce((a, b) => a + b, 0);
    lines.push(`edge counts C_ij (edge k at 60k deg), total ${+total.toPrecision(6)}:`);
    counts.forEach((c, k) => lines.push(`  k=${k} (${EDGE_NAMES[k]}): ${c}`));
  }
  if (d.h !== undefined) lines.push(`map entropy (eq. 28): ${d.h} ${units}`);
  if (d.s !== undefined) lines.push(`step entropy (eq. 31): ${d.s} ${units}`);
  return lines.join("\n");
}

// The scale bar: the longest 1, 2 or 5 x 10^k metres up to SCALE_BAR_MAX_PX at the view's scale (the
// SVG's user unit is the metre, so the view's pixels per user unit are its pixels per metre).
const SCALE_BAR_MAX_PX = 120;

function roundLengthM(maxM) {
  const k = Math.floor(Math.log10(maxM));
  for (const mantissa of [5, 2, 1]) {
    const length = Number(`${mantissa}e${k}`);
    if (length <= maxM * (1 + 1e-12)) return length;
  }
  return Number(`5e${k - 1}`);
}

function showScaleBar(bar, pxPerM) {
  if (!bar || !(pxPerM > 0) || !Number.isFinite(pxPerM)) return;
  const length = roundLengthM(SCALE_BAR_MAX_PX / pxPerM);
  bar.dataset.lengthM = String(length);
  bar.dataset.pxPerM = String(pxPerM);
  bar.querySelector(".scale-bar-line").style.width = `${length * pxPerM}px`;
  bar.querySelector(".scale-bar-label").textContent = `${+length.toPrecision(12)} m`;
}

// During a gesture the drawn SVG is moved by a CSS transform (cheap, even for 20,000 hexagons); the
// viewBox itself is set once the gesture pauses, which redraws the hexagons sharp at the new scale.
const COMMIT_MS = 150;

function initHexmap(viewer) {
  const svg = viewer.querySelector("svg.hexmap");
  if (!svg || svg.dataset.ready) return;
  svg.dataset.ready = "1";
  const canvas = viewer.querySelector(".map-canvas");
  const tip = viewer.querySelector(".hex-tip");
  const bar = viewer.querySelector("[data-role=scale-bar]");
  const home = svg.getAttribute("viewBox").split(/[\s,]+/).map(Number);
  let committed = home.slice();
  let view = home.slice();
  let timer = null;
  // user units -> element pixels for viewBox vb (preserveAspectRatio xMidYMid meet)
  const mapping = (vb) => {
    const w = svg.clientWidth;
    const h = svg.clientHeight;
    const k = Math.min(w / vb[2], h / vb[3]);
    return { k, ox: (w - vb[2] * k) / 2 - vb[0] * k, oy: (h - vb[3] * k) / 2 - vb[1] * k };
  };
  const commit = () => {
    timer = null;
    committed = view.slice();
    svg.setAttribute("viewBox", view.map((v) => v.toFixed(3)).join(" "));
    svg.style.transform = "";
  };
  const show = () => {
    const c = mapping(committed);
    const t = mapping(view);
    const s = t.k / c.k;
    svg.style.transform = `translate(${t.ox - c.ox * s}px, ${t.oy - c.oy * s}px) scale(${s})`;
    showScaleBar(bar, t.k);
    if (timer) clearTimeout(timer);
    timer = setTimeout(commit, COMMIT_MS);
  };
  showScaleBar(bar, mapping(view).k);
  window.addEventListener("resize", () => showScaleBar(bar, mapping(view).k));
  const toMap = (clientX, clientY) => {
    const box = canvas.getBoundingClientRect();
    const t = mapping(view);
    return {
      x: (clientX - box.left - canvas.clientLeft - t.ox) / t.k,
      y: (clientY - box.top - canvas.clientTop - t.oy) / t.k,
    };
  };
  const zoomAt = (point, factor) => {
    const w = Math.min(Math.max(view[2] * factor, home[2] * 0.002), home[2] * 8);
    const f = w / view[2];
    view = [point.x - (point.x - view[0]) * f, point.y - (point.y - view[1]) * f, view[2] * f, view[3] * f];
    show();
  };
  const reset = () => {
    view = home.slice();
    show();
  };
  const centre = () => ({ x: view[0] + view[2] / 2, y: view[1] + view[3] / 2 });

  canvas.addEventListener("wheel", (event) => {
    event.preventDefault();
    zoomAt(toMap(event.clientX, event.clientY), Math.exp(event.deltaY * 0.0015));
  }, { passive: false });

  let drag = null;
  canvas.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    drag = { x: event.clientX, y: event.clientY, view: view.slice(), k: mapping(view).k };
    canvas.classList.add("dragging");
    canvas.setPointerCapture(event.pointerId);
  });
  canvas.addEventListener("pointermove", (event) => {
    if (drag) {
      const dx = event.clientX - drag.x;
      const dy = event.clientY - drag.y;
      view = [drag.view[0] - dx / drag.k, drag.view[1] - dy / drag.k, drag.view[2], drag.view[3]];
      show();
      tip.hidden = true;
      return;
    }
    const target = event.target;
    if (target && target.dataset && target.dataset.q !== undefined) {
      tip.textContent = hexTipText(target, svg.dataset.units);
      tip.hidden = false;
      const box = canvas.getBoundingClientRect();
      let x = event.clientX - box.left + 14;
      let y = event.clientY - box.top + 14;
      if (x + tip.offsetWidth > box.width) x = Math.max(0, event.clientX - box.left - tip.offsetWidth - 14);
      if (y + tip.offsetHeight > box.height) y = Math.max(0, event.clientY - box.top - tip.offsetHeight - 14);
      tip.style.left = `${x}px`;
      tip.style.top = `${y}px`;
    } else {
      tip.hidden = true;
    }
  });
  const endDrag = () => {
    drag = null;
    canvas.classList.remove("dragging");
  };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("pointerleave", () => {
    if (!drag) tip.hidden = true;
  });
  canvas.addEventListener("dblclick", reset);

  for (const button of viewer.querySelectorAll("button[data-zoom]")) {
    button.addEventListener("click", () => {
      const how = button.dataset.zoom;
      if (how === "reset") {
        reset();
      } else {
        zoomAt(centre(), how === "in" ? 1 / 1.5 : 1.5);
      }
    });
  }
  const select = viewer.querySelector("select[data-role=shade]");
  if (select) {
    select.addEventListener("change", () => {
      for (const c of Array.from(svg.classList)) if (c.startsWith("shade-")) svg.classList.remove(c);
      svg.classList.add(`shade-${select.value}`);
      viewer.dataset.shade = select.value;
      const url = new URL(location.href);
      url.searchParams.set("shade", select.value);
      history.replaceState(null, "", url);
    });
  }
}

// -- images that must come through the fetch helper -------------------------------------------------
async function loadImage(img) {
  try {
    const response = await request(img.dataset.src);
    img.src = URL.createObjectURL(await response.blob());
    img.dataset.loaded = "1";
  } catch (err) {
    img.alt = `could not load: ${err.message}`;
  }
}

function initAll(root) {
  initForms(root);
  for (const head of root.querySelectorAll(".job-head[data-job-id]")) initJob(head);
  for (const viewer of root.querySelectorAll("[data-hexmap]")) initHexmap(viewer);
  for (const img of root.querySelectorAll("img[data-src]")) loadImage(img);
}

document.addEventListener("DOMContentLoaded", () => initAll(document));
