// seg3d viewer: the page's own code. Drawing, camera control, labels and picking are three.js';
// this file only wires the data written by seg3d-lift (src/viewer.rs) to them.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { CSS2DRenderer, CSS2DObject } from 'three/addons/renderers/CSS2DRenderer.js';
import { LineSegments2 } from 'three/addons/lines/LineSegments2.js';
import { LineSegmentsGeometry } from 'three/addons/lines/LineSegmentsGeometry.js';
import { LineMaterial } from 'three/addons/lines/LineMaterial.js';

const data = JSON.parse(document.getElementById('seg3d-data').textContent);

function bytes(base64) {
  const s = atob(base64);
  const out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out;
}
const color = (c) => new THREE.Color(c[0] / 255, c[1] / 255, c[2] / 255);
const css = (c) => `rgb(${c[0]}, ${c[1]}, ${c[2]})`;

document.title = data.title;
document.getElementById('title').textContent = data.title;
document.getElementById('note').textContent = `${data.note} · coordinates in the ${data.frame_id} frame, metres`;
document.getElementById('measurement').textContent = data.measurement;

const host = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true });
// Points and lines are unlit: colours given as c / 255 are drawn as the bytes c, unconverted.
renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setClearColor(color(data.clear_color));
const labels = new CSS2DRenderer();
labels.domElement.id = 'labels';
host.append(renderer.domElement, labels.domElement);

const v = data.view;
const camera = new THREE.PerspectiveCamera(v.vertical_fov_deg, 1, v.near, v.far);
camera.up.fromArray(v.up);
camera.position.fromArray(v.eye);
const controls = new OrbitControls(camera, labels.domElement);
controls.target.fromArray(v.target);
controls.zoomToCursor = true;
controls.update();

const scene = new THREE.Scene();
// three.js scales an attenuated point by (viewport height / 2) / depth, without the field of view.
const sizeScale = 1 / Math.tan(THREE.MathUtils.degToRad(v.vertical_fov_deg) / 2);
const pickable = [];

function points(cloud, rgb, what) {
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(bytes(cloud.positions).buffer), 3));
  const material = new THREE.PointsMaterial({ size: cloud.point_size_m * sizeScale, color: color(rgb) });
  if (cloud.colors) {
    geometry.setAttribute('color', new THREE.BufferAttribute(bytes(cloud.colors), 3, true));
    material.color.set(0xffffff);
    material.vertexColors = true;
  }
  const p = new THREE.Points(geometry, material);
  p.userData.what = what;
  pickable.push(p);
  return p;
}

let background = null;
if (data.background && data.background.count > 0) {
  background = points(data.background, data.background_color, 'background');
  scene.add(background);
}

const boxes = [];
for (const o of data.objects) {
  const group = new THREE.Group();
  if (o.cloud.count > 0) group.add(points(o.cloud, o.color, o.label));
  if (o.box_edges) {
    const edges = new LineSegments2(
      new LineSegmentsGeometry().setPositions(o.box_edges),
      new LineMaterial({ color: color(o.box_color), linewidth: 2.5 }),
    );
    boxes.push(edges);
    group.add(edges);
    const div = document.createElement('div');
    div.className = 'label';
    div.style.borderColor = css(o.color);
    div.append(Object.assign(document.createElement('b'), { textContent: o.label }), `\n${o.size}`);
    const label = new CSS2DObject(div);
    label.position.fromArray(o.label_anchor);
    label.center.set(0.5, 1.15); // bottom centre, a little above the box
    group.add(label);
  }
  scene.add(group);

  const row = document.createElement('label');
  const check = Object.assign(document.createElement('input'), { type: 'checkbox', checked: true });
  check.addEventListener('change', () => { group.visible = check.checked; render(); });
  const swatch = Object.assign(document.createElement('span'), { className: 'swatch' });
  swatch.style.background = css(o.color);
  row.append(check, swatch, o.legend);
  document.getElementById('objects').append(row);
}

function toggle(id, apply) {
  const el = document.getElementById(id);
  el.addEventListener('change', () => { apply(el.checked); render(); });
}
toggle('show-background', (on) => { if (background) background.visible = on; });
toggle('show-boxes', (on) => { for (const b of boxes) b.visible = on; });
toggle('show-labels', (on) => labels.domElement.classList.toggle('hidden', !on));

// Picking: the nearest point along the ray within 4 px of the cursor (at the orbit target's distance).
const raycaster = new THREE.Raycaster();
const marker = new THREE.Points(
  new THREE.BufferGeometry().setAttribute('position', new THREE.Float32BufferAttribute([0, 0, 0], 3)),
  new THREE.PointsMaterial({ size: 10, sizeAttenuation: false, color: 0xffffff, depthTest: false }),
);
marker.visible = false;
marker.frustumCulled = false;
marker.renderOrder = 1;
scene.add(marker);
const shown = (o) => { for (; o; o = o.parent) if (!o.visible) return false; return true; };
const info = document.getElementById('picked');

function pick(x, y) {
  const r = labels.domElement.getBoundingClientRect();
  raycaster.setFromCamera(new THREE.Vector2(((x - r.left) / r.width) * 2 - 1, 1 - ((y - r.top) / r.height) * 2), camera);
  const metresPerPixel = (2 * camera.position.distanceTo(controls.target) * Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2)) / r.height;
  raycaster.params.Points.threshold = 4 * metresPerPixel;
  const hit = raycaster.intersectObjects(pickable.filter(shown), false)[0];
  marker.visible = Boolean(hit);
  if (!hit) {
    info.textContent = 'no point under the cursor';
  } else {
    const p = new THREE.Vector3().fromBufferAttribute(hit.object.geometry.attributes.position, hit.index);
    marker.geometry.attributes.position.setXYZ(0, p.x, p.y, p.z);
    marker.geometry.attributes.position.needsUpdate = true;
    info.textContent = `${hit.object.userData.what}\n` +
      `x ${p.x.toFixed(4)}  y ${p.y.toFixed(4)}  z ${p.z.toFixed(4)} m (${data.frame_id} frame)`;
  }
  render();
}
let down = null;
labels.domElement.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
labels.domElement.addEventListener('pointerup', (e) => {
  // A click, not the end of a drag.
  if (down && Math.hypot(e.clientX - down[0], e.clientY - down[1]) <= 3) pick(e.clientX, e.clientY);
  down = null;
});

function render() {
  renderer.render(scene, camera);
  labels.render(scene, camera);
}
function resize() {
  const w = host.clientWidth;
  const h = host.clientHeight;
  renderer.setSize(w, h);
  labels.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  render();
}
controls.addEventListener('change', render);
window.addEventListener('resize', resize);
resize();

// For the headless-browser test: the page got this far, with this many points on the GPU, and
// these boxes (left, top, right, bottom; px) of panels and labels lie over the first view.
const root = document.documentElement.dataset;
root.seg3dPoints = pickable.reduce((n, p) => n + p.geometry.attributes.position.count, 0);
root.seg3dOverlays = JSON.stringify([...document.querySelectorAll('.panel, .label')]
  .map((e) => e.getBoundingClientRect()).filter((r) => r.width > 0)
  .map((r) => [Math.floor(r.left), Math.floor(r.top), Math.ceil(r.right), Math.ceil(r.bottom)]));
root.seg3dViewer = 'ready';
