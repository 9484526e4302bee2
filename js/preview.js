// The live preview of 'facemime live --preview': the camera with the fitted mesh over it,
// the animated face (the mask, or the user's rig) and the channels, fed over a WebSocket
// from /ws. Bundled by esbuild (npm run build) into src/facemime/viewer/static/preview.js.
//
// Messages: one JSON "init" ({triangles, names, glb}) on connecting; then each frame a JSON
// "frame" ({time, found, channels, morph: {target name: weight}, mesh: [[x, y], ...],
// latency_ms, width, height}) followed by one binary message, the camera frame as JPEG.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const $ = (id) => document.getElementById(id);
const errors = [];
function report(message) {
  errors.push(String(message));
  const box = $("errors");
  box.textContent = String(message);
  box.hidden = false;
}
window.addEventListener("error", (e) => report(`error: ${e.message}`));

const state = { frames: 0, images: 0, init: null, last: null, morph: {}, meshes: [] };

function drawCamera(bitmap, frame) {
  const canvas = $("camera");
  const ctx = canvas.getContext("2d");
  canvas.width = bitmap.width;
  canvas.height = bitmap.height;
  ctx.drawImage(bitmap, 0, 0);
  if (!frame || !frame.mesh || !state.init) return;
  const k = bitmap.width / frame.width;
  ctx.strokeStyle = frame.found ? "rgba(80, 220, 120, 0.8)" : "rgba(220, 120, 80, 0.6)";
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (const [a, b, c] of state.init.triangles) {
    const p = frame.mesh[a], q = frame.mesh[b], r = frame.mesh[c];
    ctx.moveTo(p[0] * k, p[1] * k); ctx.lineTo(q[0] * k, q[1] * k);
    ctx.lineTo(r[0] * k, r[1] * k); ctx.closePath();
  }
  ctx.stroke();
}

function drawBars(frame) {
  const canvas = $("bars");
  const ctx = canvas.getContext("2d");
  const w = canvas.clientWidth, h = canvas.clientHeight;
  canvas.width = w; canvas.height = h;
  ctx.fillStyle = "#15181c"; ctx.fillRect(0, 0, w, h);
  const names = state.init.names;
  const rows = Math.ceil(names.length / 2), rowH = h / rows;
  ctx.font = `${Math.max(9, Math.min(12, rowH - 2))}px sans-serif`;
  names.forEach((name, k) => {
    const col = k < rows ? 0 : 1, row = k % rows;
    const x = col * w / 2, y = row * rowH;
    const v = frame.channels[k] || 0;
    ctx.fillStyle = "#2f6f4f"; ctx.fillRect(x + 120, y + 2, (w / 2 - 130) * v, rowH - 3);
    ctx.fillStyle = "#c9d1d9"; ctx.fillText(name, x + 4, y + rowH - 3);
  });
}

function makeScene(gltf) {
  const canvas = $("face");
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x20242a);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 1.6));
  const key = new THREE.DirectionalLight(0xffffff, 1.8);
  key.position.set(1.5, 2, 4);
  scene.add(key);
  scene.add(gltf.scene);
  gltf.scene.traverse((o) => { if (o.isMesh && o.morphTargetDictionary) state.meshes.push(o); });
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  const camera = new THREE.PerspectiveCamera(30, 1, size / 100, size * 100);
  camera.position.set(centre.x, centre.y, centre.z + size * 1.35);
  camera.lookAt(centre);
  return () => {
    const { clientWidth: w, clientHeight: h } = canvas;
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
    for (const mesh of state.meshes) {
      for (const [name, index] of Object.entries(mesh.morphTargetDictionary)) {
        mesh.morphTargetInfluences[index] = state.morph[name] ?? 0;
      }
    }
    renderer.render(scene, camera);
  };
}

async function main() {
  const url = `ws://${window.location.host}/ws`;
  const socket = new WebSocket(url);
  socket.binaryType = "blob";
  let render = null;
  let pending = null;
  socket.addEventListener("error", () => report(`cannot connect to ${url}`));
  socket.addEventListener("close", () => { $("status").textContent = "the session ended"; });
  socket.addEventListener("message", async (event) => {
    if (typeof event.data === "string") {
      const message = JSON.parse(event.data);
      if (message.type === "init") {
        state.init = message;
        if (message.glb) {
          const buffer = await (await fetch(message.glb)).arrayBuffer();
          new GLTFLoader().parse(buffer, "", (gltf) => { render = makeScene(gltf); },
            (e) => report(`the face cannot be loaded: ${e.message ?? e}`));
        }
        document.body.dataset.ready = "1";
      } else if (message.type === "frame") {
        state.frames += 1;
        state.last = message;
        state.morph = message.morph || {};
        pending = message;
        drawBars(message);
        $("status").textContent = `${message.found ? "face found" : "face lost"}, ` +
          `${message.time.toFixed(2)} s, latency ${message.latency_ms.toFixed(0)} ms`;
        if (render) render();
      }
    } else {
      const bitmap = await createImageBitmap(event.data);
      state.images += 1;
      drawCamera(bitmap, pending);
    }
  });
}

// For tests and the curious.
window.facemimePreview = {
  errors,
  state: () => ({
    frames: state.frames, images: state.images, ready: !!state.init,
    meshes: state.meshes.length,
    influences: state.meshes.map((m) => Object.fromEntries(
      Object.entries(m.morphTargetDictionary).map(([n, i]) => [n, m.morphTargetInfluences[i]]))),
    last: state.last,
  }),
};

main().catch((e) => report(e.message ?? String(e)));
