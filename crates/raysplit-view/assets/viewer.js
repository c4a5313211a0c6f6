// raysplit viewer front end: one ES module for the page `raysplit view` serves and for the
// notebook widget (`rs.view` in Jupyter, through anywidget). `mount` drives the controls
// (viewer.html) over a link: the page's talks to its server (PUT /api/scene, frames by long
// polling), the widget's to the kernel over the widget's comm (patches up, frames down as
// binary buffers, each acknowledged once shown). Either way only the newest edit is sent, one
// at a time, and the frames are previews while the state changes, the exact frame at rest.

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const unit = (a) => mul(a, 1 / Math.hypot(...a));

// Builds the viewer in `root` (holding viewer.html's markup) over `link`. Returns
// {ready: a promise of the first state shown, sending, pending: whether an edit is in flight
// or waiting}.
export function mount(root, link) {
  const $ = (id) => root.querySelector(`#${id}`);
  const img = $("view");
  let scene = null; // the normalized state, as last returned
  let initialCamera = null;
  let hist = null;
  let shown = 0; // frames shown (data-frame)

  // -------------------------------------------------------------------------------------------
  // Talking to the server or kernel

  let sending = false;
  let pending = null;

  function showError(msg) {
    $("error").textContent = msg || "";
  }

  // Merges `patch` into what is waiting to be sent and sends when nothing is in flight.
  async function put(patch) {
    pending = Object.assign(pending || {}, patch);
    if (sending) return;
    sending = true;
    try {
      while (pending) {
        const body = pending;
        pending = null;
        const answer = await link.put(body);
        if (answer.later) continue; // the link answers on its own (answered below)
        if (answer.error) {
          showError(answer.error);
        } else {
          showError("");
          scene = answer.scene;
          if (!pending) syncControls();
        }
      }
    } catch (e) {
      showError(`server unreachable: ${e}`);
    } finally {
      sending = false;
    }
  }

  // Shows one frame ({state, status, blob}; no blob: a status only, such as an error).
  async function show(f) {
    if (!f.blob) {
      $("status").textContent = f.status;
      return;
    }
    const url = URL.createObjectURL(f.blob);
    const old = img.src;
    await new Promise((res) => {
      img.onload = res;
      img.onerror = res;
      img.src = url;
    });
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    // Previews are smaller: shown at the frame's size.
    if (scene) img.style.width = `${scene.camera.width}px`;
    shown += 1;
    img.dataset.state = f.state;
    img.dataset.frame = String(shown);
    $("status").textContent = f.status;
  }

  // The answer to the newest edit, where the link does not wait for it.
  function answered(a) {
    if (a.error) {
      showError(a.error);
      return;
    }
    showError("");
    scene = a.scene;
    if (!pending && !drag && tfDrag < 0) syncControls();
  }

  // A state set elsewhere (the kernel): the controls and the orbit follow it.
  function external(s) {
    if (sending || pending) return; // our own answers come with the put
    scene = s;
    orbit = orbitFrom(scene.camera);
    syncControls();
  }

  // -------------------------------------------------------------------------------------------
  // Camera: orbit about the target around the scene's up vector, pan, zoom


  let orbit = null; // {target, dist, yaw, pitch, up, a, b, cam}

  function orbitFrom(cam) {
    const up = unit(cam.up);
    // A basis (a, b) of the plane normal to up.
    const seed = Math.abs(up[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
    const a = unit(cross(up, cross(seed, up)));
    const b = cross(up, a);
    const off = sub(cam.eye, cam.target);
    const dist = Math.hypot(...off);
    const pitch = Math.asin(Math.max(-1, Math.min(1, dot(off, up) / dist)));
    const yaw = Math.atan2(dot(off, b), dot(off, a));
    return { target: cam.target.slice(), dist, yaw, pitch, up, a, b, cam: { ...cam } };
  }

  function cameraOf(o) {
    const c = Math.cos(o.pitch);
    const dir = add(add(mul(o.a, c * Math.cos(o.yaw)), mul(o.b, c * Math.sin(o.yaw))), mul(o.up, Math.sin(o.pitch)));
    const cam = { ...o.cam, eye: add(o.target, mul(dir, o.dist)), target: o.target, up: o.up };
    if (cam.view_height !== undefined) cam.view_height = o.viewHeight ?? cam.view_height;
    cam.width = Number($("width").value) || cam.width;
    cam.height = Number($("height").value) || cam.height;
    return cam;
  }

  function sendCamera() {
    put({ camera: cameraOf(orbit) });
  }

  let drag = null;
  img.addEventListener("contextmenu", (e) => e.preventDefault());
  img.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
    img.setPointerCapture(e.pointerId);
    img.style.cursor = "grabbing";
  });
  img.addEventListener("pointermove", (e) => {
    if (!drag || !orbit) return;
    const dx = e.clientX - drag.x;
    const dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) {
      const fwd = unit(sub(orbit.target, cameraOf(orbit).eye));
      const right = unit(cross(fwd, orbit.up));
      const trueUp = cross(right, fwd);
      const k = orbit.dist / Math.max(1, img.clientHeight);
      orbit.target = add(orbit.target, add(mul(right, -dx * k), mul(trueUp, dy * k)));
    } else {
      orbit.yaw -= dx * 0.01;
      orbit.pitch = Math.max(-1.55, Math.min(1.55, orbit.pitch + dy * 0.01));
    }
    sendCamera();
  });
  img.addEventListener("pointerup", () => {
    drag = null;
    img.style.cursor = "grab";
  });
  img.addEventListener(
    "wheel",
    (e) => {
      if (!orbit) return;
      e.preventDefault();
      const f = Math.exp(e.deltaY * 0.001);
      orbit.dist *= f;
      if (orbit.cam.view_height !== undefined) orbit.viewHeight = (orbit.viewHeight ?? orbit.cam.view_height) * f;
      sendCamera();
    },
    { passive: false },
  );
  $("reset-view").addEventListener("click", () => {
    orbit = orbitFrom(initialCamera);
    $("width").value = initialCamera.width;
    $("height").value = initialCamera.height;
    sendCamera();
  });

  // ---------------------------------------------------------------------------------------------
  // Transfer function editor over the histogram

  const tfCanvas = $("tf");
  const ctx = tfCanvas.getContext("2d");
  let points = []; // [{d, a, c: [r, g, b] linear}]
  let selected = -1;
  let sigmaMax = 1;
  let tfDrag = -1;

  const toSrgb = (x) => (x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055);
  const toLinear = (x) => (x <= 0.04045 ? x / 12.92 : Math.pow((x + 0.055) / 1.055, 2.4));
  const hex = (c) =>
    "#" + c.map((x) => Math.round(Math.max(0, Math.min(1, toSrgb(x))) * 255).toString(16).padStart(2, "0")).join("");
  const unhex = (h) => [1, 3, 5].map((i) => toLinear(parseInt(h.slice(i, i + 2), 16) / 255));

  function span() {
    let lo = hist ? hist.lo : 0;
    let hi = hist ? hist.hi : 1;
    for (const p of points) {
      lo = Math.min(lo, p.d);
      hi = Math.max(hi, p.d);
    }
    return hi > lo ? [lo, hi] : [lo - 0.5, hi + 0.5];
  }
  const X = (d) => {
    const [lo, hi] = span();
    return ((d - lo) / (hi - lo)) * (tfCanvas.width - 12) + 6;
  };
  const D = (x) => {
    const [lo, hi] = span();
    return lo + ((x - 6) / (tfCanvas.width - 12)) * (hi - lo);
  };
  const Y = (a) => tfCanvas.height - 6 - (a / sigmaMax) * (tfCanvas.height - 12);
  const A = (y) => Math.max(0, ((tfCanvas.height - 6 - y) / (tfCanvas.height - 12)) * sigmaMax);

  function drawTf() {
    const w = tfCanvas.width;
    const h = tfCanvas.height;
    ctx.clearRect(0, 0, w, h);
    if (hist) {
      const n = hist.counts.length;
      const top = Math.log1p(Math.max(...hist.counts));
      ctx.fillStyle = "#3a3a3a";
      for (let i = 0; i < n; i++) {
        const d0 = hist.lo + ((hist.hi - hist.lo) * i) / n;
        const d1 = hist.lo + ((hist.hi - hist.lo) * (i + 1)) / n;
        const bh = (Math.log1p(hist.counts[i]) / top) * (h - 12);
        ctx.fillRect(X(d0), h - 6 - bh, Math.max(1, X(d1) - X(d0)), bh);
      }
    }
    if (points.length) {
      // Colour band along the bottom, then the absorption polyline and its points.
      for (let x = 6; x < w - 6; x++) {
        ctx.fillStyle = hex(rgbAt(D(x)));
        ctx.fillRect(x, h - 5, 1, 5);
      }
      ctx.strokeStyle = "#eee";
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      points.forEach((p, i) => (i ? ctx.lineTo(X(p.d), Y(p.a)) : ctx.moveTo(X(p.d), Y(p.a))));
      ctx.stroke();
      points.forEach((p, i) => {
        ctx.beginPath();
        ctx.arc(X(p.d), Y(p.a), i === selected ? 6 : 4.5, 0, 2 * Math.PI);
        ctx.fillStyle = hex(p.c);
        ctx.fill();
        ctx.strokeStyle = i === selected ? "#fff" : "#888";
        ctx.stroke();
      });
    }
  }

  function rgbAt(d) {
    if (d <= points[0].d) return points[0].c;
    for (let i = 1; i < points.length; i++) {
      const p = points[i - 1];
      const q = points[i];
      if (d < q.d) {
        const t = (d - p.d) / (q.d - p.d || 1);
        return p.c.map((x, k) => x + (q.c[k] - x) * t);
      }
    }
    return points[points.length - 1].c;
  }

  function sendTf() {
    put({
      transfer_function: {
        type: "points",
        density: points.map((p) => p.d),
        absorption: points.map((p) => p.a),
        color: points.map((p) => p.c),
        opacity_scale: scene.transfer_function.opacity_scale,
      },
    });
    drawTf();
  }

  function pointAt(x, y) {
    let best = -1;
    let bestD = 9;
    points.forEach((p, i) => {
      const dd = Math.hypot(X(p.d) - x, Y(p.a) - y);
      if (dd < bestD) {
        bestD = dd;
        best = i;
      }
    });
    return best;
  }

  function canvasXY(e) {
    const r = tfCanvas.getBoundingClientRect();
    return [((e.clientX - r.left) * tfCanvas.width) / r.width, ((e.clientY - r.top) * tfCanvas.height) / r.height];
  }

  tfCanvas.addEventListener("pointerdown", (e) => {
    const [x, y] = canvasXY(e);
    let i = pointAt(x, y);
    if (i < 0) {
      // A new point on the click, its colour what the TF had there.
      const d = D(x);
      const p = { d, a: A(y), c: rgbAt(d) };
      i = points.findIndex((q) => q.d > d);
      if (i < 0) i = points.length;
      points.splice(i, 0, p);
      sendTf();
    }
    selected = i;
    tfDrag = i;
    $("point-color").value = hex(points[i].c);
    tfCanvas.setPointerCapture(e.pointerId);
    drawTf();
  });
  tfCanvas.addEventListener("pointermove", (e) => {
    if (tfDrag < 0) return;
    const [x, y] = canvasXY(e);
    const p = points[tfDrag];
    const lo = tfDrag > 0 ? points[tfDrag - 1].d : -Infinity;
    const hi = tfDrag < points.length - 1 ? points[tfDrag + 1].d : Infinity;
    p.d = Math.max(lo, Math.min(hi, D(x)));
    p.a = A(y);
    sendTf();
  });
  tfCanvas.addEventListener("pointerup", () => {
    tfDrag = -1;
  });
  tfCanvas.addEventListener("dblclick", (e) => {
    const [x, y] = canvasXY(e);
    const i = pointAt(x, y);
    if (i >= 0 && points.length > 2) {
      points.splice(i, 1);
      selected = -1;
      sendTf();
    }
  });
  $("point-color").addEventListener("input", (e) => {
    if (selected < 0 || selected >= points.length) return;
    points[selected].c = unhex(e.target.value);
    sendTf();
  });
  $("sigma-max").addEventListener("change", (e) => {
    const v = Number(e.target.value);
    if (v > 0) sigmaMax = v;
    drawTf();
  });
  $("preset").addEventListener("change", (e) => {
    const v = e.target.value;
    e.target.value = "";
    if (v.startsWith("auto:")) {
      put({ transfer_function: { type: "auto", colormap: v.slice(5) } }).then(fitSigma);
    } else if (v === "peaks") {
      const [lo, hi] = span();
      const centers = [0.3, 0.55, 0.8].map((t) => lo + t * (hi - lo));
      put({
        transfer_function: {
          type: "peaks",
          centers,
          width: (hi - lo) / 10,
          absorption: [sigmaMax * 0.8],
          colors: [
            [0.9, 0.25, 0.1],
            [0.2, 0.8, 0.3],
            [0.15, 0.35, 0.95],
          ],
        },
      });
    }
  });

  function fitSigma() {
    const m = Math.max(...scene.transfer_function.absorption, 0);
    sigmaMax = m > 0 ? m * 1.25 : 1;
    $("sigma-max").value = Number(sigmaMax.toPrecision(3));
    drawTf();
  }

  // ---------------------------------------------------------------------------------------------
  // Render controls

  function syncControls() {
    const r = scene.render;
    const tf = scene.transfer_function;
    if (tfDrag < 0) {
      points = tf.density.map((d, i) => ({ d, a: tf.absorption[i], c: tf.color[i] }));
      if (selected >= points.length) selected = -1;
      drawTf();
    }
    $("method").value = r.method;
    $("tolerance").value = String(r.tolerance);
    $("step").value = r.step;
    $("quadrature").value = r.quadrature;
    $("shading").checked = r.shading;
    $("isovalues").value = (r.isovalues || []).join(", ");
    $("background").value = hex(r.background);
    $("transparent").checked = r.transparent;
    $("certify").checked = r.certify;
    const crop = r.crop || [[0, 0, 0], hist ? hist.dims.map((n) => n - 1) : [1, 1, 1]];
    $("crop").checked = Boolean(r.crop);
    ["x", "y", "z"].forEach((axis, a) => {
      $(`crop-${axis}0`).value = crop[0][a];
      $(`crop-${axis}1`).value = crop[1][a];
      if (hist) {
        $(`crop-${axis}0`).max = hist.dims[a] - 2;
        $(`crop-${axis}1`).max = hist.dims[a] - 1;
      }
    });
    if (document.activeElement !== $("width")) $("width").value = scene.camera.width;
    if (document.activeElement !== $("height")) $("height").value = scene.camera.height;
  }

  function sendRender(change) {
    const r = { ...scene.render, ...change };
    if (r.quadrature === "adaptive") delete r.samples;
    if (!r.crop) delete r.crop;
    if (!r.isovalues || r.isovalues.length === 0) {
      delete r.isovalues;
      delete r.iso_colors;
    }
    put({ render: r });
  }

  $("method").addEventListener("change", (e) => sendRender({ method: e.target.value }));
  $("tolerance").addEventListener("change", (e) => sendRender({ tolerance: Number(e.target.value) }));
  $("step").addEventListener("change", (e) => sendRender({ step: Number(e.target.value) }));
  $("quadrature").addEventListener("change", (e) => sendRender({ quadrature: e.target.value }));
  $("shading").addEventListener("change", (e) => sendRender({ shading: e.target.checked }));
  $("background").addEventListener("input", (e) => sendRender({ background: unhex(e.target.value) }));
  $("transparent").addEventListener("change", (e) => sendRender({ transparent: e.target.checked }));
  $("certify").addEventListener("change", (e) => sendRender({ certify: e.target.checked }));
  $("isovalues").addEventListener("change", (e) => {
    const v = e.target.value
      .split(/[ ,;]+/)
      .filter((s) => s.length)
      .map(Number);
    if (v.some((x) => !Number.isFinite(x))) {
      showError("isovalues: expected numbers separated by commas");
      return;
    }
    const colors = v.map((_, i) => scene.render.iso_colors?.[i] || [1, 1, 1, 0.5]);
    sendRender({ isovalues: v, iso_colors: colors });
  });
  function sendCrop() {
    if (!$("crop").checked) {
      sendRender({ crop: null });
      return;
    }
    const v = (id) => Math.round(Number($(id).value));
    sendRender({
      crop: [
        [v("crop-x0"), v("crop-y0"), v("crop-z0")],
        [v("crop-x1"), v("crop-y1"), v("crop-z1")],
      ],
    });
  }
  for (const id of ["crop", "crop-x0", "crop-x1", "crop-y0", "crop-y1", "crop-z0", "crop-z1"]) {
    $(id).addEventListener("change", sendCrop);
  }
  for (const id of ["width", "height"]) {
    $(id).addEventListener("change", () => orbit && sendCamera());
  }

  link.bindSaves({ savePng: $("save-png"), saveScene: $("save-scene"), sceneNow: () => scene });
  $("load-scene").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    e.target.value = "";
    if (!file) return;
    let s;
    try {
      s = JSON.parse(await file.text());
    } catch (err) {
      showError(`${file.name}: not JSON (${err.message})`);
      return;
    }
    delete s.volume; // the viewer's volume stays
    await put(s);
    if (scene && s.camera) {
      orbit = orbitFrom(scene.camera);
    }
    fitSigma();
  });

  // ---------------------------------------------------------------------------------------------

  // -------------------------------------------------------------------------------------------

  async function start() {
    const first = await link.load();
    scene = first.scene;
    hist = first.hist;
    initialCamera = scene.camera;
    orbit = orbitFrom(scene.camera);
    syncControls();
    fitSigma();
    link.frames(show, external, answered);
  }

  const ready = start();
  ready.catch((e) => showError(String(e)));
  return {
    ready,
    get sending() {
      return sending;
    },
    get pending() {
      return pending;
    },
  };
}

// ---------------------------------------------------------------------------------------------
// The page's link: its server's API, every request with the session token

function serverLink(token) {
  const api = (path) => `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}`;
  return {
    async load() {
      const [s, h] = await Promise.all([fetch(api("/api/scene")), fetch(api("/api/histogram"))]);
      return { scene: await s.json(), hist: await h.json() };
    },
    async put(patch) {
      const r = await fetch(api("/api/scene"), {
        method: "PUT",
        headers: { "content-type": "application/json" },
        body: JSON.stringify(patch),
      });
      const answer = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
      return r.ok ? { scene: answer } : { error: answer.error || `HTTP ${r.status}` };
    },
    async frames(show) {
      const showError = (m) => (document.getElementById("error").textContent = m);
      let after = 0;
      for (;;) {
        let r;
        try {
          r = await fetch(api(`/api/frame?after=${after}`));
        } catch (e) {
          showError(`server unreachable: ${e}`);
          await new Promise((res) => setTimeout(res, 1000));
          continue;
        }
        if (r.status === 204) continue; // no new frame within the poll time
        if (!r.ok) {
          showError(`frame: HTTP ${r.status}`);
          await new Promise((res) => setTimeout(res, 1000));
          continue;
        }
        after = Number(r.headers.get("x-raysplit-frame"));
        const state = r.headers.get("x-raysplit-state");
        const status = decodeURIComponent(r.headers.get("x-raysplit-status") || "");
        const blob = await r.blob();
        await show({ state, status, blob: blob.size ? blob : null });
      }
    },
    bindSaves({ savePng, saveScene }) {
      // Saves are limited to one at a time per client: this page names itself.
      const client = Array.from(crypto.getRandomValues(new Uint8Array(8)), (b) => b.toString(16).padStart(2, "0")).join("");
      savePng.href = api(`/api/save.png?client=${client}`);
      saveScene.href = api("/api/scene?download=1");
    },
  };
}

// ---------------------------------------------------------------------------------------------
// The widget's link: the kernel over the widget's comm (anywidget's model)

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 60_000);
}

function kernelLink(model) {
  let seq = 0; // edits sent
  let onAnswer = null;
  let shown = Promise.resolve(); // frames are shown in order
  let showFrame = null;
  let onScene = null;
  // The newest state known here, as this page writes JSON: the kernel's own text writes 45.0
  // where JSON.stringify writes 45, so texts are compared in one form or every answer to this
  // page's edits would look like a change made elsewhere (and reset a drag's orbit to it).
  let lastScene = JSON.stringify(JSON.parse(model.get("_scene")));
  const onMsg = (msg, buffers) => {
    if (msg.type === "frame") {
      const blob = buffers && buffers.length ? new Blob([buffers[0]], { type: msg.mime }) : null;
      // Acknowledged once shown: the kernel sends at most two ahead of the acknowledgements.
      shown = shown
        .then(() => showFrame && showFrame({ state: msg.state, status: msg.status, blob }))
        .catch(() => {})
        .then(() => model.send({ type: "ack", id: msg.id }));
    } else if (msg.type === "put-done") {
      // Edits are not waited for (the comm keeps them in order): errors are shown, and the
      // newest edit's state is the controls'.
      if (msg.scene) lastScene = JSON.stringify(msg.scene);
      if (onAnswer && (msg.error || msg.seq === seq)) onAnswer(msg.error ? { error: msg.error } : { scene: msg.scene });
    } else if (msg.type === "saved") {
      if (buffers && buffers.length) download(new Blob([buffers[0]], { type: "image/png" }), "raysplit.png");
      else onError(msg.error || "Save PNG failed");
    }
  };
  let onError = () => {};
  const onChange = () => {
    const scene = JSON.parse(model.get("_scene"));
    const s = JSON.stringify(scene);
    if (s === lastScene) return;
    lastScene = s;
    if (onScene) onScene(scene);
  };
  model.on("msg:custom", onMsg);
  model.on("change:_scene", onChange);
  return {
    async load() {
      return { scene: JSON.parse(model.get("_scene")), hist: JSON.parse(model.get("_histogram")) };
    },
    async put(patch) {
      seq += 1;
      model.send({ type: "put", seq, patch });
      return { later: true };
    },
    frames(show, external, answered) {
      showFrame = show;
      onScene = external;
      onAnswer = answered;
      model.send({ type: "ready" });
    },
    bindSaves({ savePng, saveScene, sceneNow }) {
      onError = (m) => (savePng.closest(".raysplit").querySelector("#error").textContent = m);
      savePng.removeAttribute("href");
      savePng.addEventListener("click", (e) => {
        e.preventDefault();
        model.send({ type: "save" });
      });
      saveScene.addEventListener("click", (e) => {
        e.preventDefault();
        download(new Blob([JSON.stringify(sceneNow(), null, 2)], { type: "application/json" }), "scene.json");
      });
    },
    close() {
      model.off("msg:custom", onMsg);
      model.off("change:_scene", onChange);
    },
  };
}

/// The anywidget front end of `rs.view`.
export default {
  render({ model, el }) {
    el.innerHTML = model.get("_markup");
    const root = el.querySelector(".raysplit");
    const cam = JSON.parse(model.get("_scene")).camera;
    root.style.height = `${Math.min(900, Math.max(420, cam.height + 60))}px`;
    const link = kernelLink(model);
    // Frames are sent only while the widget is on screen.
    const seen = new IntersectionObserver((entries) => {
      const visible = entries.some((e) => e.isIntersecting);
      if (model.get("_visible") !== visible) {
        model.set("_visible", visible);
        model.save_changes();
      }
    });
    seen.observe(el);
    mount(root, link);
    return () => {
      seen.disconnect();
      link.close();
      if (model.get("_visible")) {
        model.set("_visible", false);
        model.save_changes();
      }
    };
  },
};

// The page: started by its own document (the widget imports the module and calls render).
if (typeof document !== "undefined" && document.body && "raysplitPage" in document.body.dataset) {
  const viewer = mount(document.querySelector(".raysplit"), serverLink(document.body.dataset.token));
  // Scripts driving the page read these as globals, as the page's classic script had them.
  Object.defineProperties(window, {
    sending: { get: () => viewer.sending },
    pending: { get: () => viewer.pending },
  });
}
