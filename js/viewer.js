// The facemime viewer: the driver video and the animated face in sync, with the
// action-unit curves. Bundled by esbuild (npm run build) into
// src/facemime/viewer/static/viewer.js; 'facemime view' serves it with data.json,
// face.glb and driver.mp4 beside index.html.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const $ = (id) => document.getElementById(id);
const COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4",
  "#f032e6", "#bfef45", "#fabed4", "#469990", "#dcbeff", "#9a6324", "#fffac8"];

// -- errors, shown on the page itself ---------------------------------------------------
const errors = [];
function report(message) {
  errors.push(String(message));
  const box = $("errors");
  const line = document.createElement("div");
  line.textContent = String(message);
  box.appendChild(line);
  box.hidden = false;
}
window.addEventListener("error", (e) => report(`error: ${e.message}`));
window.addEventListener("unhandledrejection", (e) => report(`error: ${e.reason?.message ?? e.reason}`));

async function fetchOk(url, what) {
  let response;
  try {
    response = await fetch(url);
  } catch (e) {
    throw new Error(`cannot load ${what} (${url}): ${e.message}`);
  }
  if (!response.ok) throw new Error(`cannot load ${what} (${url}): HTTP ${response.status}`);
  return response;
}

async function loadData() {
  const response = await fetchOk("data.json", "the performance data");
  let data;
  try {
    data = await response.json();
  } catch (e) {
    throw new Error(`data.json is not valid JSON: ${e.message}`);
  }
  if (data.format !== "facemime.view/1") {
    throw new Error(`data.json is not a facemime view (format ${JSON.stringify(data.format)}, ` +
      `expected "facemime.view/1")`);
  }
  return data;
}

async function loadFace(url) {
  const buffer = await (await fetchOk(url, "the face")).arrayBuffer();
  return new Promise((resolve, reject) => {
    new GLTFLoader().parse(buffer, "", resolve,
      (e) => reject(new Error(`${url} is not a valid glTF file: ${e.message ?? e}`)));
  });
}

// -- the 3D view --------------------------------------------------------------------------
// Options in the page's address: ?background=RRGGBB (the 3D view's colour) and ?yaw=DEG
// (the camera turned around the face, positive towards the subject's left cheek).
function viewOptions() {
  const params = new URLSearchParams(window.location.search);
  const hex = params.get("background");
  const yaw = Number(params.get("yaw") ?? 0);
  return {
    background: hex && /^[0-9a-fA-F]{6}$/.test(hex) ? parseInt(hex, 16) : 0x20242a,
    yaw: Number.isFinite(yaw) ? yaw : 0,
  };
}

function makeScene(canvas, gltf) {
  const options = viewOptions();
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(options.background);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 1.6));
  const key = new THREE.DirectionalLight(0xffffff, 1.8);
  key.position.set(1.5, 2, 4);
  scene.add(key);
  scene.add(gltf.scene);
  let mesh = null;
  gltf.scene.traverse((o) => { if (o.isMesh && o.morphTargetInfluences && !mesh) mesh = o; });
  if (!mesh) gltf.scene.traverse((o) => { if (o.isMesh && !mesh) mesh = o; });
  if (!mesh) throw new Error("face.glb holds no mesh");
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  const camera = new THREE.PerspectiveCamera(30, 1, size / 100, size * 100);
  const turn = THREE.MathUtils.degToRad(options.yaw);
  camera.position.set(centre.x + size * 1.35 * Math.sin(turn), centre.y,
    centre.z + size * 1.35 * Math.cos(turn));
  const controls = new OrbitControls(camera, canvas);
  controls.target.copy(centre);
  controls.update();
  function resize() {
    const { clientWidth: w, clientHeight: h } = canvas;
    if (canvas.width !== Math.round(w * renderer.getPixelRatio()) ||
        canvas.height !== Math.round(h * renderer.getPixelRatio())) {
      renderer.setSize(w, h, false);
      camera.aspect = w / Math.max(h, 1);
      camera.updateProjectionMatrix();
    }
  }
  return { renderer, scene, camera, controls, mesh, resize };
}

// -- the action-unit curves ---------------------------------------------------------------
// The curves come in groups (data.groups: the mouth, the eyes, the brows, ...), one panel
// each with its own scale and its name, so that a unit of small range is not flattened by
// one of large range. Within a group each curve has its own colour, the legend's.
function groupsOf(data) {
  if (Array.isArray(data.groups) && data.groups.length) return data.groups;
  return [{ name: "", units: data.units.map((_, k) => k) }];
}

function unitColours(data) {
  const colours = new Array(data.units.length).fill(COLOURS[0]);
  for (const group of groupsOf(data)) {
    group.units.forEach((k, j) => {
      colours[k] = group.units.length <= COLOURS.length ? COLOURS[j]
        : `hsl(${Math.round((360 * j) / group.units.length)}, 75%, ${j % 2 ? 70 : 55}%)`;
    });
  }
  return colours;
}

function drawPlot(canvas, data, time) {
  const groups = groupsOf(data);
  const colours = unitColours(data);
  const ctx = canvas.getContext("2d");
  const ratio = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  canvas.width = Math.round(w * ratio);
  canvas.height = Math.round(h * ratio);
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.fillStyle = "#15181c";
  ctx.fillRect(0, 0, w, h);
  const t0 = data.time[0], t1 = data.time[data.time.length - 1];
  const pad = 6;
  const x = (t) => pad + (w - 2 * pad) * (t1 > t0 ? (t - t0) / (t1 - t0) : 0);
  const band = (h - 2 * pad) / groups.length;
  const step = Math.max(1, Math.floor(data.time.length / (2 * w)));
  groups.forEach((group, g) => {
    let lo = 0, hi = 0;
    for (const row of data.weights) {
      for (const k of group.units) {
        if (Number.isFinite(row[k])) { lo = Math.min(lo, row[k]); hi = Math.max(hi, row[k]); }
      }
    }
    if (hi - lo < 1e-6) hi = lo + 1;
    const top = pad + g * band, bottom = top + band - 2;
    const y = (v) => bottom - (bottom - top - 2) * (v - lo) / (hi - lo);
    ctx.strokeStyle = "#3a3f46";
    ctx.beginPath(); ctx.moveTo(pad, y(0)); ctx.lineTo(w - pad, y(0)); ctx.stroke();
    if (g > 0) {
      ctx.strokeStyle = "#2a2e34";
      ctx.beginPath(); ctx.moveTo(0, top - 1); ctx.lineTo(w, top - 1); ctx.stroke();
    }
    for (const k of group.units) {
      ctx.strokeStyle = colours[k];
      ctx.lineWidth = 1.3;
      ctx.beginPath();
      for (let i = 0; i < data.time.length; i += step) {
        const px = x(data.time[i]), py = y(data.weights[i][k]);
        if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
      }
      ctx.stroke();
    }
    if (group.name) {
      ctx.fillStyle = "#9aa3ad";
      ctx.font = "11px sans-serif";
      ctx.fillText(`${group.name} (${lo.toFixed(2)} to ${hi.toFixed(2)})`, pad + 2, top + 11);
    }
  });
  ctx.strokeStyle = "#ffffff";
  ctx.lineWidth = 1.5;
  ctx.beginPath(); ctx.moveTo(x(time), 0); ctx.lineTo(x(time), h); ctx.stroke();
  return { x, t0, t1, pad, w };
}

function legend(data) {
  const box = $("legend");
  const colours = unitColours(data);
  for (const group of groupsOf(data)) {
    if (group.name) {
      const head = document.createElement("span");
      head.className = "group";
      head.textContent = `${group.name}:`;
      box.appendChild(head);
    }
    for (const k of group.units) {
      const unit = data.units[k];
      const item = document.createElement("span");
      item.className = "unit";
      item.innerHTML = `<i style="background:${colours[k]}"></i>`;
      item.appendChild(document.createTextNode(unit.name ? `${unit.id} ${unit.name}` : unit.id));
      box.appendChild(item);
    }
  }
}

// -- the player ---------------------------------------------------------------------------
function frameAt(data, t) {
  // The last frame whose time is <= t (binary search).
  let lo = 0, hi = data.time.length - 1;
  if (t <= data.time[0]) return 0;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (data.time[mid] <= t + 1e-6) lo = mid; else hi = mid - 1;
  }
  return lo;
}

async function main() {
  const data = await loadData();
  document.title = `facemime: ${data.title}`;
  $("title").textContent = data.title;
  const video = $("video");
  if (data.video) {
    video.src = data.video;
    video.addEventListener("error", () => {
      const code = video.error ? video.error.code : "?";
      report(`the driver video ${data.video} cannot be played (media error ${code}): ` +
        `${video.error?.message || "unsupported or damaged file"}`);
    });
  } else {
    $("video-cell").hidden = true;
  }
  const gltf = await loadFace(data.glb);
  const view = makeScene($("face"), gltf);
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const actions = gltf.animations.map((clip) => {
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
    return action;
  });
  legend(data);
  const scrub = $("scrub");
  const t0 = data.time[0], t1 = data.time[data.time.length - 1];
  scrub.min = t0; scrub.max = t1; scrub.step = "any"; scrub.value = t0;
  const state = { time: t0, playing: false, clockStart: 0, timeStart: t0 };

  function showFace(t) {
    for (const action of actions) action.time = Math.min(Math.max(t, 0), action.getClip().duration);
    mixer.update(0);
    view.resize();
    view.controls.update();
    view.renderer.render(view.scene, view.camera);
  }
  function show(t) {
    state.time = Math.min(Math.max(t, t0), t1);
    showFace(state.time);
    scrub.value = state.time;
    const i = frameAt(data, state.time);
    $("clock").textContent = `frame ${i + 1} / ${data.time.length}  ${state.time.toFixed(2)} s` +
      (data.success[i] ? "" : "  (no face: held)");
    plot = drawPlot($("plot"), data, state.time);
  }
  let plot = null;
  function seek(t) {
    state.time = Math.min(Math.max(t, t0), t1);
    if (data.video) video.currentTime = Math.max(0, state.time - data.offset);
    state.timeStart = state.time;
    state.clockStart = performance.now();
    show(state.time);
  }
  function play() {
    if (state.time >= t1) seek(t0);
    state.playing = true;
    state.clockStart = performance.now();
    state.timeStart = state.time;
    $("play").textContent = "Pause";
    if (data.video) video.play().catch((e) => report(`the driver video does not play: ${e.message}`));
  }
  function pause() {
    state.playing = false;
    $("play").textContent = "Play";
    if (data.video) {
      video.pause();
      state.time = video.currentTime + data.offset;
    }
    show(state.time);
  }
  function step(by) {
    pause();
    const i = Math.min(Math.max(frameAt(data, state.time) + by, 0), data.time.length - 1);
    seek(data.time[i]);
  }
  $("play").addEventListener("click", () => (state.playing ? pause() : play()));
  $("prev").addEventListener("click", () => step(-1));
  $("next").addEventListener("click", () => step(1));
  scrub.addEventListener("input", () => { if (state.playing) pause(); seek(Number(scrub.value)); });
  $("plot").addEventListener("click", (e) => {
    if (!plot) return;
    const f = (e.offsetX - plot.pad) / Math.max(plot.w - 2 * plot.pad, 1);
    seek(plot.t0 + f * (plot.t1 - plot.t0));
  });
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement && e.target.type !== "range") return;
    if (e.key === " ") { e.preventDefault(); state.playing ? pause() : play(); }
    if (e.key === "ArrowLeft") { e.preventDefault(); step(-1); }
    if (e.key === "ArrowRight") { e.preventDefault(); step(1); }
  });
  if (data.video) video.addEventListener("ended", () => { if (state.playing) pause(); });

  function tick() {
    if (state.playing) {
      let t;
      if (data.video) t = video.currentTime + data.offset;
      else t = state.timeStart + (performance.now() - state.clockStart) / 1000;
      if (t >= t1 && !data.video) { show(t1); pause(); } else show(t);
    } else {
      view.resize();
      view.controls.update();
      view.renderer.render(view.scene, view.camera);
    }
    requestAnimationFrame(tick);
  }
  // For tests and for the curious: the state of the page.
  window.facemimeViewer = {
    seek, play, pause, step, errors,
    state: () => ({
      time: state.time,
      frame: frameAt(data, state.time),
      playing: state.playing,
      videoTime: data.video ? video.currentTime : null,
      videoReady: data.video ? video.readyState : null,
      weights: Array.from(view.mesh.morphTargetInfluences || []),
      targetNames: Object.keys(view.mesh.morphTargetDictionary || {}),
      groups: groupsOf(data).map((g) => g.name),
      colours: unitColours(data),
    }),
  };
  show(t0);
  requestAnimationFrame(tick);
  document.body.dataset.ready = "1";
}

main().catch((e) => {
  report(e.message ?? String(e));
  document.body.dataset.ready = "error";
});
