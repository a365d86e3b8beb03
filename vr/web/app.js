// meshtwin VR page: draws the live mesh sent by meshtwin-vr over a WebSocket
// (`meshtwin/vr@1`: a topology, then geometry updates), on screen or in an immersive-vr session.
import * as THREE from 'three';
import { OrbitControls } from '/vendor/OrbitControls.js';

const FORMAT = 'meshtwin/vr@1';
const TUBE_RADIUS = 0.008; // metres: the drawn members (the real bands are 60 mm wide strips)
const MAX_BACKOFF_MS = 2000;

// What the page knows, for people and for tests.
const status = {
  connected: false,
  connections: 0,
  topology: false,
  name: null,
  vertices: 0,
  members: 0,
  seq: null,
  updates: 0,
  receivedAt: null, // ms since the epoch, when the last update arrived
  lastLatencyMs: null, // publish to arrival, one clock
  drawnSeq: null,
  frames: 0,
  xrFrames: 0,
  xr: 'none', // none | unsupported | supported | presenting | ended | failed: <why>
  errors: [],
};
window.meshtwin = status;

function note(err) {
  const text = String(err);
  status.errors.push(text);
  if (status.errors.length > 20) status.errors.shift();
  console.warn('meshtwin:', text);
}

// Scene: the mesh stands 2 m in front of the viewer's origin, its base on the floor.
const renderer = new THREE.WebGLRenderer({ antialias: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
renderer.xr.setReferenceSpaceType('local-floor');
document.getElementById('view').appendChild(renderer.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d2024);
const camera = new THREE.PerspectiveCamera(55, window.innerWidth / window.innerHeight, 0.02, 50);
camera.position.set(0, 1.2, 1.2);
// On screen: drag to orbit, wheel to zoom, around the mesh's middle (the headset's pose
// replaces the camera's while presenting).
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 0.9, -2.0);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(2, 4, 3);
scene.add(sun);
const grid = new THREE.GridHelper(6, 30, 0x8a8f98, 0x4a4f58);
scene.add(grid);

const mesh = new THREE.Group();
scene.add(mesh);
const unitCylinder = new THREE.CylinderGeometry(1, 1, 1, 10, 1, false); // along +y
const tubeMaterial = new THREE.MeshStandardMaterial({ roughness: 0.55, metalness: 0.05 });
const cylMaterial = new THREE.MeshStandardMaterial({ color: 0xd0d3d8, roughness: 0.4, metalness: 0.3 });
const frameMaterial = new THREE.MeshStandardMaterial({ color: 0x8b6a45, roughness: 0.8 });
let topo = null;
let tubes = null;
let cylinders = null;
let frameBars = null;

const up = new THREE.Vector3(0, 1, 0);
const tmpA = new THREE.Vector3();
const tmpB = new THREE.Vector3();
const tmpD = new THREE.Vector3();
const tmpQ = new THREE.Quaternion();
const tmpS = new THREE.Vector3();
const tmpM = new THREE.Matrix4();
const tmpC = new THREE.Color();

// A cylinder of `radius` from a to b, as an instance matrix.
function segmentMatrix(a, b, radius, out) {
  tmpD.subVectors(b, a);
  const len = tmpD.length();
  if (len < 1e-9) return out.makeScale(0, 0, 0);
  tmpQ.setFromUnitVectors(up, tmpD.multiplyScalar(1 / len));
  tmpS.set(radius, len, radius);
  tmpA.addVectors(a, b).multiplyScalar(0.5);
  return out.compose(tmpA, tmpQ, tmpS);
}

function colourOf(value, range) {
  if (value === null || value === undefined || !Number.isFinite(value)) return tmpC.setRGB(0.55, 0.55, 0.55);
  const t = Math.min(1, Math.max(0, (value - range[0]) / (range[1] - range[0])));
  // blue (shortest) -> green -> red (longest), as the Rerun view
  if (t < 0.5) {
    const s = t / 0.5;
    return tmpC.setRGB(0.1 * (1 - s), 0.35 + 0.45 * s, 1.0 - 0.8 * s);
  }
  const s = (t - 0.5) / 0.5;
  return tmpC.setRGB(0.1 + 0.9 * s, 0.8 - 0.65 * s, 0.2 - 0.1 * s);
}

function checkTag(msg) {
  if (!msg || msg.format !== FORMAT) throw new Error(`unknown format ${msg && msg.format}`);
}

function onTopology(msg) {
  if (!Array.isArray(msg.vertices) || !Array.isArray(msg.members)) throw new Error('topology without vertices or members');
  topo = msg;
  // Centre the mesh on x, stand it on the floor, 2 m ahead.
  let minX = Infinity, maxX = -Infinity, minY = Infinity, minZ = Infinity, maxZ = -Infinity;
  for (const [x, y, z] of msg.vertices) {
    minX = Math.min(minX, x); maxX = Math.max(maxX, x); minY = Math.min(minY, y);
    minZ = Math.min(minZ, z); maxZ = Math.max(maxZ, z);
  }
  mesh.position.set(-(minX + maxX) / 2, -minY, -2.0 - (minZ + maxZ) / 2);
  for (const obj of [cylinders, frameBars]) if (obj) { mesh.remove(obj); obj.dispose(); }
  cylinders = new THREE.InstancedMesh(unitCylinder, cylMaterial, msg.vertices.length);
  frameBars = new THREE.InstancedMesh(unitCylinder, frameMaterial, Math.max(1, msg.frame.length));
  frameBars.count = msg.frame.length;
  mesh.add(cylinders, frameBars);
  status.topology = true;
  status.name = msg.name || null;
  status.vertices = msg.vertices.length;
  status.members = msg.members.length;
  document.getElementById('name').textContent = msg.name || 'meshtwin';
}

function onGeometry(msg) {
  if (!topo) throw new Error('geometry before topology');
  const nv = topo.vertices.length, nm = topo.members.length;
  if (msg.vertices.length !== nv || msg.members.length !== nm || msg.normals.length !== nv) {
    throw new Error(`geometry of ${msg.vertices.length} vertices, ${msg.members.length} members; topology has ${nv}, ${nm}`);
  }
  if (!Number.isInteger(msg.seq) || (seqFloor !== null && msg.seq <= seqFloor)) {
    throw new Error(`update ${msg.seq} is not after ${seqFloor} on this connection`);
  }
  seqFloor = msg.seq;
  let segments = 0;
  for (const m of msg.members) segments += Math.max(0, m.length - 1);
  if (!tubes || tubes.instanceMatrix.count < segments) {
    if (tubes) { mesh.remove(tubes); tubes.dispose(); }
    tubes = new THREE.InstancedMesh(unitCylinder, tubeMaterial, segments);
    mesh.add(tubes);
  }
  tubes.count = segments;
  let k = 0;
  msg.members.forEach((pts, i) => {
    const c = colourOf(msg.colour.values[i], msg.colour.range);
    for (let j = 1; j < pts.length; j++) {
      tmpB.fromArray(pts[j - 1]);
      const b = new THREE.Vector3().fromArray(pts[j]);
      tubes.setMatrixAt(k, segmentMatrix(tmpB, b, TUBE_RADIUS, tmpM));
      tubes.setColorAt(k, c);
      k++;
    }
  });
  tubes.instanceMatrix.needsUpdate = true;
  if (tubes.instanceColor) tubes.instanceColor.needsUpdate = true;
  const h = topo.cylinder_height, r = topo.vertex_radius;
  msg.vertices.forEach((v, i) => {
    const c = new THREE.Vector3().fromArray(v);
    const n = new THREE.Vector3().fromArray(msg.normals[i]);
    const a = c.clone().addScaledVector(n, -h / 2);
    const b = c.clone().addScaledVector(n, h / 2);
    cylinders.setMatrixAt(i, segmentMatrix(a, b, r, tmpM));
  });
  cylinders.instanceMatrix.needsUpdate = true;
  topo.frame.forEach(([i, j], f) => {
    const a = new THREE.Vector3().fromArray(msg.vertices[i]);
    const b = new THREE.Vector3().fromArray(msg.vertices[j]);
    frameBars.setMatrixAt(f, segmentMatrix(a, b, 0.02, tmpM));
  });
  frameBars.instanceMatrix.needsUpdate = true;
  status.seq = msg.seq;
  status.updates += 1;
  status.receivedAt = Date.now();
  status.lastLatencyMs = status.receivedAt - msg.sent_ms;
  document.getElementById('seq').textContent = String(msg.seq);
  document.getElementById('colour').textContent =
    `colour: ${msg.colour.label} (${msg.colour.range[0]} blue to ${msg.colour.range[1]} red)` +
    (msg.converged ? '' : ', solve not converged');
}

// The socket: reconnects with a growing delay when it drops.
let socket = null;
let backoff = 250;
let seqFloor = null; // the last update of this connection (a restarted server counts from 1)
function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`;
  socket = new WebSocket(url);
  socket.onopen = () => {
    status.connected = true;
    status.connections += 1;
    seqFloor = null;
    backoff = 250;
    document.getElementById('conn').textContent = 'live';
  };
  socket.onmessage = (ev) => {
    try {
      const msg = JSON.parse(ev.data);
      checkTag(msg);
      if (msg.kind === 'topology') onTopology(msg);
      else if (msg.kind === 'geometry') onGeometry(msg);
      else throw new Error(`unknown kind ${msg.kind}`);
    } catch (err) {
      note(err);
    }
  };
  socket.onclose = () => {
    status.connected = false;
    document.getElementById('conn').textContent = 'reconnecting';
    setTimeout(connect, backoff);
    backoff = Math.min(MAX_BACKOFF_MS, backoff * 2);
  };
  socket.onerror = () => {}; // onclose follows
}
connect();

// Age of the last update, on the panel.
setInterval(() => {
  const el = document.getElementById('age');
  el.textContent = status.receivedAt === null ? 'no update yet'
    : `${((Date.now() - status.receivedAt) / 1000).toFixed(1)} s ago`;
}, 250);

// Enter VR.
const button = document.getElementById('enter-vr');
async function setupXr() {
  if (!navigator.xr) { status.xr = 'unsupported'; button.textContent = 'VR not available'; return; }
  const ok = await navigator.xr.isSessionSupported('immersive-vr').catch(() => false);
  status.xr = ok ? 'supported' : 'unsupported';
  button.disabled = !ok;
  if (!ok) button.textContent = 'VR not available';
}
button.addEventListener('click', async () => {
  if (renderer.xr.isPresenting) { renderer.xr.getSession().end(); return; }
  try {
    const session = await navigator.xr.requestSession('immersive-vr', { optionalFeatures: ['local-floor'] });
    session.addEventListener('end', () => { status.xr = 'ended'; button.textContent = 'Enter VR'; });
    await renderer.xr.setSession(session);
    status.xr = 'presenting';
    button.textContent = 'Exit VR';
  } catch (err) {
    status.xr = `failed: ${err}`;
    note(err);
  }
});
setupXr();

window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});

// The render loop (the XR session's frames while presenting). After a frame that drew a new
// update, the page tells the server, which times it.
renderer.setAnimationLoop(() => {
  renderer.render(scene, camera);
  status.frames += 1;
  if (renderer.xr.isPresenting) status.xrFrames += 1;
  if (status.seq !== null && status.drawnSeq !== status.seq) {
    status.drawnSeq = status.seq;
    if (socket && socket.readyState === WebSocket.OPEN) {
      socket.send(JSON.stringify({ format: FORMAT, kind: 'shown', seq: status.seq }));
    }
  }
});
