// The 3D views, drawn by three.js: the analysed surface coloured by a per-vertex field, and
// deployed.glb with its `deploy` animation, the target as a ghost and the colour modes.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

// A colour ramp from low to high (viridis stops), shared by the surfaces and the legends.
const RAMP = ['#440154', '#3b528b', '#21918c', '#5ec962', '#fde725'];
const RAMP_COLOURS = RAMP.map((c) => new THREE.Color(c));
const SEAM = new THREE.Color('#e66100');
const ANCHOR = new THREE.Color('#1a1a1a');
const PLAIN = new THREE.Color('#d9d9d9');
const MARK = '#d6006f';

function rampColour(t, out) {
  const x = Math.min(Math.max(Number.isFinite(t) ? t : 1, 0), 1) * (RAMP_COLOURS.length - 1);
  const i = Math.min(Math.floor(x), RAMP_COLOURS.length - 2);
  return out.lerpColors(RAMP_COLOURS[i], RAMP_COLOURS[i + 1], x - i);
}

/** Fills `legend` with the ramp from `lo` to `hi` and a caption, or with swatches. */
export function showLegend(legend, spec) {
  legend.replaceChildren();
  if (!spec) return;
  const swatches = (list) => {
    for (const [colour, text] of list) {
      const swatch = document.createElement('span');
      swatch.className = 'swatch';
      swatch.style.background = colour;
      const label = document.createElement('span');
      label.textContent = text;
      legend.append(swatch, label);
    }
  };
  if (spec.swatches) {
    swatches(spec.swatches);
    return;
  }
  const ramp = document.createElement('span');
  ramp.className = 'ramp';
  ramp.style.background = `linear-gradient(to right, ${RAMP.join(', ')})`;
  const lo = document.createElement('span');
  lo.textContent = spec.format(spec.lo);
  const hi = document.createElement('span');
  hi.textContent = spec.format(spec.hi);
  const caption = document.createElement('span');
  caption.textContent = spec.caption;
  legend.append(caption, lo, ramp, hi);
  swatches(spec.extra || []);
}

/** A canvas with a camera the user turns and zooms (OrbitControls), rendered on demand. */
export class View3d {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio);
    this.renderer.setClearColor(0xeceff3);
    container.replaceChildren(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8090a0, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(1, 2, 3);
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.001, 100);
    this.camera.add(sun);
    this.scene.add(this.camera);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.addEventListener('change', () => this.render());
    this.content = new THREE.Group();
    this.scene.add(this.content);
    this.tick = null;
    this.resizer = new ResizeObserver(() => this.resize());
    this.resizer.observe(container);
    this.resize();
  }

  resize() {
    const w = this.container.clientWidth || 1;
    const h = this.container.clientHeight || 1;
    this.renderer.setSize(w, h);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  /** Replaces what the view shows and frames it. */
  show(object) {
    this.clear();
    this.content.add(object);
    this.frame();
  }

  /**
   * Looks at what is visible from the front and above, near enough that it fills most of the
   * canvas: the distance is scaled until the box's projected corners reach 95% of the view.
   */
  frame() {
    const box = new THREE.Box3();
    this.content.updateMatrixWorld(true);
    // Precise: the vertices as drawn, morph targets applied, not the bounds of every target.
    this.content.traverseVisible((o) => {
      if (o.isMesh || o.isPoints) box.expandByObject(o, true);
    });
    if (box.isEmpty()) return;
    const centre = box.getCenter(new THREE.Vector3());
    const direction = new THREE.Vector3(0.3, -1, 0.9).normalize();
    const corners = [0, 1, 2, 3, 4, 5, 6, 7].map((k) => new THREE.Vector3(
      k & 1 ? box.max.x : box.min.x, k & 2 ? box.max.y : box.min.y, k & 4 ? box.max.z : box.min.z));
    let distance = 2 * Math.max(box.getSize(new THREE.Vector3()).length(), 1e-6);
    this.camera.up.set(0, 0, 1);
    for (let i = 0; i < 4; i++) {
      this.camera.near = distance / 100;
      this.camera.far = distance * 100;
      this.camera.position.copy(centre).addScaledVector(direction, distance);
      this.camera.lookAt(centre);
      this.camera.updateProjectionMatrix();
      this.camera.updateMatrixWorld();
      let extent = 0;
      for (const c of corners) {
        const p = c.clone().project(this.camera);
        extent = Math.max(extent, Math.abs(p.x), Math.abs(p.y));
      }
      distance *= extent / 0.95;
    }
    this.controls.target.copy(centre);
    this.controls.update();
    this.render();
  }

  clear() {
    this.content.traverse((o) => {
      o.geometry?.dispose();
      if (o.material) [o.material].flat().forEach((m) => m.dispose());
    });
    this.content.clear();
  }

  render() {
    if (this.tick) this.tick();
    this.renderer.render(this.scene, this.camera);
  }
}

const number = (x) => (Math.abs(x) >= 0.01 && Math.abs(x) < 1e4 ? x.toPrecision(3) : x.toExponential(2));

/**
 * Shows the analysed surface of `POST /v1/analyses` coloured by `field` ('log_scale' or
 * 'mean_curvature'), the repaired vertices as marks and, for an infeasible surface, where the
 * sheet must grow most. Returns the legend's description.
 */
export function showSurface(view, analysis, field) {
  const s = analysis.surface;
  const positions = new Float32Array(s.positions_mm.flat());
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(positions, 3));
  geometry.setIndex(s.faces.flat());
  geometry.computeVertexNormals();
  // The flat sheet is e^u times the surface, so the linkage grows by e^-u from sheet to
  // surface; shown relative to where it grows least, the field runs from 1 to the scale ratio.
  let uMax = -Infinity;
  for (const u of s.log_scale) uMax = Math.max(uMax, u);
  const values = field === 'log_scale'
    ? s.log_scale.map((u) => Math.exp(uMax - u))
    : s.mean_curvature_per_mm.map((h) => (h === null ? NaN : h));
  let lo = Infinity, hi = -Infinity;
  for (const v of values) {
    if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  const colours = new Float32Array(values.length * 3);
  const c = new THREE.Color();
  values.forEach((v, i) => {
    if (Number.isFinite(v)) rampColour((v - lo) / (hi - lo || 1), c);
    else c.copy(PLAIN);
    c.toArray(colours, 3 * i);
  });
  geometry.setAttribute('color', new THREE.BufferAttribute(colours, 3));
  const group = new THREE.Group();
  group.add(new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({
    vertexColors: true, side: THREE.DoubleSide, roughness: 0.8,
  })));
  const extra = [];
  if (s.repaired_vertices.length > 0) {
    const marks = new Float32Array(s.repaired_vertices.flatMap((v) => s.positions_mm[v]));
    const points = new THREE.BufferGeometry();
    points.setAttribute('position', new THREE.BufferAttribute(marks, 3));
    group.add(new THREE.Points(points, new THREE.PointsMaterial({ color: MARK, size: 7, sizeAttenuation: false })));
    extra.push([MARK, `repaired (${s.repaired_vertices.length} vertices moved)`]);
  }
  const scale = analysis.report.scale;
  if (!analysis.feasible && scale?.u_min_at) {
    const radius = new THREE.Box3().setFromBufferAttribute(geometry.attributes.position)
      .getSize(new THREE.Vector3()).length() / 60;
    const marker = new THREE.Mesh(new THREE.SphereGeometry(radius, 16, 12), new THREE.MeshBasicMaterial({ color: 0xa4001d }));
    marker.position.fromArray(scale.u_min_at.position);
    group.add(marker);
    extra.push(['#a4001d', 'must grow most here']);
  }
  view.show(group);
  return field === 'log_scale'
    ? { lo, hi, format: (x) => `${number(x)}×`, caption: 'growth from the flat sheet, relative to the least', extra }
    : { lo, hi, format: (x) => `${number(x)}/mm`, caption: 'mean curvature', extra };
}

/**
 * A design's deployed.glb in `view`, with `linkage` (linkage.json) for seams and anchors.
 * Returns the controller of the page's controls: colour modes, the deploy animation, and the
 * target and rest-state visibility.
 */
export async function showDesign(view, glb, linkage) {
  const gltf = await new GLTFLoader().parseAsync(glb, '');
  const root = gltf.scene;
  const deployed = root.getObjectByName('linkage_deployed');
  const target = root.getObjectByName('target_surface');
  const rest = root.getObjectByName('linkage_rest');
  const mesh = deployed.isMesh ? deployed : deployed.getObjectByProperty('isMesh', true);
  // One colour per triangle needs three corners per triangle; keep each corner's vertex index
  // to look up the per-vertex fields and linkage.json.
  const corner = Array.from(mesh.geometry.index.array);
  mesh.geometry = mesh.geometry.toNonIndexed();
  mesh.updateMorphTargets();
  const geometry = mesh.geometry;
  mesh.material.vertexColors = true;
  mesh.material.needsUpdate = true;
  const colour = geometry.attributes.color;
  const base = geometry.attributes.position;
  const clip = gltf.animations.find((a) => a.name === 'deploy');
  const mixer = new THREE.AnimationMixer(root);
  const action = clip ? mixer.clipAction(clip) : null;
  const duration = clip ? clip.duration : 0;
  // Seeking sets the action's own time: a finished LoopOnce action pauses itself, and the
  // mixer does not move a paused action.
  const seek = (seconds) => {
    action.enabled = true;
    action.paused = false;
    action.time = Math.min(Math.max(seconds, 0), duration);
    mixer.update(0);
  };
  if (action) {
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
    seek(duration);
  }
  let playing = false;
  let last = 0;
  let onTime = () => {};
  view.tick = () => {
    if (!playing || !action) return;
    const now = performance.now();
    mixer.update(Math.min((now - last) / 1000, 0.1));
    last = now;
    onTime(action.time / duration);
    if (action.time >= duration) playing = false;
    else requestAnimationFrame(() => view.render());
  };
  view.show(root);

  const anchors = new Set(linkage.anchors || []);
  const seamVertices = new Set((linkage.seams || []).flat());
  const field = (name) => geometry.attributes[name]?.array ?? null;
  const modes = {
    triangle_size() {
      const sides = [];
      const p = new THREE.Vector3(), q = new THREE.Vector3(), r = new THREE.Vector3();
      for (let t = 0; t < base.count / 3; t++) {
        p.fromBufferAttribute(base, 3 * t);
        q.fromBufferAttribute(base, 3 * t + 1);
        r.fromBufferAttribute(base, 3 * t + 2);
        sides.push((p.distanceTo(q) + q.distanceTo(r) + r.distanceTo(p)) / 3);
      }
      return ramped(sides.flatMap((s) => [s, s, s]), 'triangle side', 'mm');
    },
    deviation() {
      const values = field('_deviation_mm');
      return values ? ramped(values, 'simulated deviation', 'mm') : null;
    },
    target_distance() {
      const values = field('_target_distance_mm');
      return values ? ramped(values, 'distance to the target', 'mm') : null;
    },
    seams() {
      const c = new THREE.Color();
      for (let k = 0; k < colour.count; k++) {
        const t = k - (k % 3);
        const vs = [corner[t], corner[t + 1], corner[t + 2]];
        c.copy(vs.some((v) => seamVertices.has(v)) ? SEAM : vs.some((v) => anchors.has(v)) ? ANCHOR : PLAIN);
        colour.setXYZ(k, c.r, c.g, c.b);
      }
      colour.needsUpdate = true;
      return {
        swatches: [
          ['#e66100', `on a seam (${(linkage.seams || []).length} seam pairs)`],
          ['#1a1a1a', `anchored to the support (${anchors.size} vertices)`],
          ['#d9d9d9', 'other triangles'],
        ],
      };
    },
  };
  function ramped(values, caption, unit) {
    let lo = Infinity, hi = -Infinity;
    for (const v of values) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    const c = new THREE.Color();
    for (let k = 0; k < colour.count; k++) {
      rampColour((values[k] - lo) / (hi - lo || 1), c);
      colour.setXYZ(k, c.r, c.g, c.b);
    }
    colour.needsUpdate = true;
    return { lo, hi, caption, format: (x) => `${number(x)} ${unit}` };
  }

  return {
    duration,
    hasField: (name) => field(name) !== null,
    /** Colours the linkage; returns the legend, or null when the design lacks the field. */
    setMode(mode) {
      const legend = modes[mode]();
      view.render();
      return legend;
    },
    setTime(fraction) {
      if (!action) return;
      playing = false;
      seek(fraction * duration);
      view.render();
    },
    play(onFraction) {
      if (!action) return;
      onTime = onFraction;
      seek(action.time >= duration ? 0 : action.time);
      playing = true;
      last = performance.now();
      view.render();
    },
    pause() {
      playing = false;
    },
    get playing() {
      return playing;
    },
    showTarget(visible) {
      target.visible = visible;
      view.render();
    },
    showRest(visible) {
      rest.visible = visible;
      view.frame();
    },
  };
}
