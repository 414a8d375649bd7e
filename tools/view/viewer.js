// mneu view: the page. Served by `mneu view` (data from /api/...) or embedded in a static report
// (data in <script id="mneu-data">). Needs THREE (three.js r111) and THREE.OrbitControls.
//
// The mesh view's camera is the renderer's: pinhole intrinsics fx = fy = width / 2 / tan(fov_x / 2),
// cx = width / 2, cy = height / 2, a pixel's ray through its integer index (field/camera.hpp), so the
// projection matrix below adds half a pixel to the principal point (WebGL samples pixel centres).
// Meshes are drawn as mneu's rasterizer draws them (extract/raster.hpp): vertex colour times the
// head-light 0.35 + 0.65 |n . d|, n the face normal and d the direction from the eye to the face's
// first vertex, from both sides, on black.
(function () {
  'use strict';

  const LABELS = [
    { name: 'unchanged', color: [0.62, 0.62, 0.62] },
    { name: 'moved', color: [0.2, 0.45, 0.95] },
    { name: 'added', color: [0.15, 0.8, 0.25] },
    { name: 'painted', color: [0.9, 0.25, 0.8] },
  ];
  const REMOVED = { name: 'removed (source)', color: [0.95, 0.2, 0.15] };
  const SOURCE_MOVED = { name: 'moved (source, wireframe: the surface before the edit)', color: [0.55, 0.75, 1.0], hex: 0x8cbfff };
  const NO_COLOR = 0.6;  // the rasterizer's grey for meshes without colours
  const VIRIDIS = [[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551],
                   [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]];  // mneu grad's ramp
  const ARROW_COLOR = 0xff6a1a;
  const $ = (id) => document.getElementById(id);

  // ---- data --------------------------------------------------------------------------------------

  function parsePayload(buf) {
    const dv = new DataView(buf);
    const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
    if (magic !== 'MNV1') throw new Error('not a mesh payload');
    const hlen = dv.getUint32(4, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, hlen)));
    const base = 8 + hlen, arrays = {};
    const types = { f32: Float32Array, u32: Uint32Array, u8: Uint8Array };
    for (const a of header.arrays) arrays[a.name] = new types[a.type](buf, base + a.offset, a.count);
    return { header: header, arrays: arrays };
  }

  function base64ToBuffer(s) {
    const bin = atob(s), u = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; ++i) u[i] = bin.charCodeAt(i);
    return u.buffer;
  }

  async function fetchOk(url, opts) {
    const r = await fetch(url, opts);
    if (!r.ok) {
      let msg = r.status + ' ' + r.statusText;
      try { msg = (await r.json()).error || msg; } catch (e) { /* not JSON */ }
      throw new Error(msg);
    }
    return r;
  }

  function serverSource() {
    return {
      scene: async () => (await fetchOk('api/scene')).json(),
      mesh: async (i) => parsePayload(await (await fetchOk('api/mesh/' + i)).arrayBuffer()),
      grad: async () => parsePayload(await (await fetchOk('api/grad')).arrayBuffer()),
    };
  }

  function embeddedSource(data) {
    return {
      scene: async () => data,
      mesh: async (i) => (data.payloads[i] ? parsePayload(base64ToBuffer(data.payloads[i])) : null),
      grad: async () => null,
    };
  }

  // ---- geometry and shading ---------------------------------------------------------------------

  const vertexShader = [
    'attribute vec3 vcolor;', 'attribute vec3 fnormal;', 'attribute vec3 fv0;',
    'varying vec3 vColor;', 'varying float vShade;',
    'void main() {',
    '  vColor = vcolor;',
    '  vShade = 0.35 + 0.65 * abs(dot(fnormal, normalize(fv0 - cameraPosition)));',
    '  gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0);',
    '}'].join('\n');
  const fragmentShader = [
    'varying vec3 vColor;', 'varying float vShade;',
    'void main() { gl_FragColor = vec4(vColor * vShade, 1.0); }'].join('\n');
  const meshMaterial = new THREE.ShaderMaterial({ vertexShader: vertexShader, fragmentShader: fragmentShader,
                                                  side: THREE.DoubleSide });

  // Triangles as a soup (three corners per face), each corner carrying the face normal and the face's
  // first vertex: the rasterizer's per-face head-light. `faces` selects faces (all when null).
  function soupGeometry(pos, index, faces) {
    const list = faces || null, nf = list ? list.length : index.length / 3;
    const P = new Float32Array(nf * 9), N = new Float32Array(nf * 9), V0 = new Float32Array(nf * 9);
    for (let k = 0; k < nf; ++k) {
      const f = list ? list[k] : k;
      const a = index[3 * f] * 3, b = index[3 * f + 1] * 3, c = index[3 * f + 2] * 3;
      const ux = pos[b] - pos[a], uy = pos[b + 1] - pos[a + 1], uz = pos[b + 2] - pos[a + 2];
      const vx = pos[c] - pos[a], vy = pos[c + 1] - pos[a + 1], vz = pos[c + 2] - pos[a + 2];
      let nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      const nn = Math.hypot(nx, ny, nz);
      if (nn > 0) { nx /= nn; ny /= nn; nz /= nn; }
      const corners = [a, b, c];
      for (let j = 0; j < 3; ++j) {
        const o = 9 * k + 3 * j, v = corners[j];
        P[o] = pos[v]; P[o + 1] = pos[v + 1]; P[o + 2] = pos[v + 2];
        N[o] = nx; N[o + 1] = ny; N[o + 2] = nz;
        V0[o] = pos[a]; V0[o + 1] = pos[a + 1]; V0[o + 2] = pos[a + 2];
      }
    }
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(P, 3));
    g.setAttribute('fnormal', new THREE.BufferAttribute(N, 3));
    g.setAttribute('fv0', new THREE.BufferAttribute(V0, 3));
    g.setAttribute('vcolor', new THREE.BufferAttribute(new Float32Array(nf * 9), 3));
    g.userData = { index: index, faces: list };
    g.computeBoundingSphere();
    g.computeBoundingBox();
    return g;
  }

  // Per-vertex colours (a function v -> [r, g, b] in [0, 1]) onto the soup's corners.
  function paint(g, colorOf) {
    const attr = g.getAttribute('vcolor'), C = attr.array, index = g.userData.index, list = g.userData.faces;
    const nf = C.length / 9;
    for (let k = 0; k < nf; ++k) {
      const f = list ? list[k] : k;
      for (let j = 0; j < 3; ++j) {
        const c = colorOf(index[3 * f + j]), o = 9 * k + 3 * j;
        C[o] = c[0]; C[o + 1] = c[1]; C[o + 2] = c[2];
      }
    }
    attr.needsUpdate = true;
  }

  function fileColors(arrays) {
    const col = arrays.color;
    if (!col) return () => [NO_COLOR, NO_COLOR, NO_COLOR];
    return (v) => [col[3 * v] / 255, col[3 * v + 1] / 255, col[3 * v + 2] / 255];
  }

  function viridis(t) {
    t = Math.min(Math.max(isFinite(t) ? t : 1, 0), 1) * 4;
    const i = Math.min(Math.floor(t), 3), f = t - i, a = VIRIDIS[i], b = VIRIDIS[i + 1];
    return [a[0] * (1 - f) + b[0] * f, a[1] * (1 - f) + b[1] * f, a[2] * (1 - f) + b[2] * f];
  }

  // ---- the view ---------------------------------------------------------------------------------

  class View {
    constructor(canvas, frameS) {
      this.canvas = canvas;
      this.renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: false, preserveDrawingBuffer: true });
      this.renderer.setClearColor(0x000000, 1);
      this.scene = new THREE.Scene();
      this.camera = new THREE.PerspectiveCamera(50, 1, 0.01, 100);
      this.camera.up.set(0, 0, 1);
      this.fovX = 0.9;
      this.S = frameS;  // NeuS -> display, row-major 4 x 4
      this.controls = new THREE.OrbitControls(this.camera, canvas);
      this.controls.screenSpacePanning = true;
      this.controls.addEventListener('change', () => this.draw());
      this.fixedSize = null;
      new ResizeObserver(() => this.resize()).observe(canvas.parentElement);
      this.resize();
    }

    resize() {
      if (this.fixedSize) return;
      const r = this.canvas.parentElement.getBoundingClientRect();
      this.renderer.setPixelRatio(window.devicePixelRatio || 1);
      this.renderer.setSize(Math.max(1, Math.floor(r.width)), Math.max(1, Math.floor(r.height)), false);
      this.draw();
    }

    setFixedSize(w, h) {
      this.fixedSize = [w, h];
      this.renderer.setPixelRatio(1);
      this.renderer.setSize(w, h, true);
      this.draw();
    }

    size() { return [this.canvas.width, this.canvas.height]; }

    // The pinhole projection of field/camera.hpp at the drawing buffer's size (see the top).
    applyProjection() {
      const [W, H] = this.size();
      const fx = 0.5 * W / Math.tan(0.5 * this.fovX), fy = fx, cx = 0.5 * W, cy = 0.5 * H;
      const dist = this.camera.position.distanceTo(this.controls.target);
      const n = Math.max(1e-4, 0.01 * dist), f = 100 * dist + 10;
      this.camera.projectionMatrix.set(
        2 * fx / W, 0, 1 - 2 * (cx + 0.5) / W, 0,
        0, 2 * fy / H, 2 * (cy + 0.5) / H - 1, 0,
        0, 0, -(f + n) / (f - n), -2 * f * n / (f - n),
        0, 0, -1, 0);
      this.camera.projectionMatrixInverse.getInverse(this.camera.projectionMatrix);
      this.camera.fov = 2 * Math.atan(0.5 * H / fy) * 180 / Math.PI;  // OrbitControls pans by it
    }

    draw() {
      if (!this.controls) return;
      this.applyProjection();
      this.renderer.render(this.scene, this.camera);
      if (this.onDraw) this.onDraw();
    }

    // The camera as the server takes it: c2w (row-major, OpenCV axes) in the display frame, fov_x, size.
    cameraState(width, height) {
      this.camera.updateMatrixWorld();
      const e = this.camera.matrixWorld.elements, c2w = [];  // three.js: column-major, camera looks down -z
      for (let r = 0; r < 3; ++r) c2w.push(e[r], -e[4 + r], -e[8 + r], e[12 + r]);
      c2w.push(0, 0, 0, 1);
      const [W, H] = this.size();
      return { c2w: c2w, fov_x: this.fovX, width: width || W, height: height || H };
    }

    lookAt(eye, target, fovX) {
      if (fovX) this.fovX = fovX;
      this.camera.position.set(eye[0], eye[1], eye[2]);
      this.controls.target.set(target[0], target[1], target[2]);
      this.controls.update();
      this.draw();
    }

    // A camera {c2w, fov_x}: its centre, looking along its +z at the current distance (roll-free).
    setCameraState(cam) {
      const m = cam.c2w, eye = [m[3], m[7], m[11]], fwd = [m[2], m[6], m[10]];
      const d = Math.max(this.camera.position.distanceTo(this.controls.target), 1e-3);
      this.lookAt(eye, [eye[0] + d * fwd[0], eye[1] + d * fwd[1], eye[2] + d * fwd[2]], cam.fov_x);
    }

    // mneu render --orbit's first view: 2.5 NeuS units away, 30 degrees up, fov 0.9, mapped by S.
    orbitView() {
      const S = this.S, map = (p) => [0, 1, 2].map((r) => S[r][0] * p[0] + S[r][1] * p[1] + S[r][2] * p[2] + S[r][3]);
      const el = 30 * Math.PI / 180;
      this.lookAt(map([2.5 * Math.cos(el), 0, 2.5 * Math.sin(el)]), map([0, 0, 0]), 0.9);
    }

    frame(box) {
      if (box.isEmpty()) return this.orbitView();
      const c = box.getCenter(new THREE.Vector3()), r = Math.max(box.getSize(new THREE.Vector3()).length() / 2, 1e-6);
      const [W, H] = this.size(), fovY = 2 * Math.atan(Math.tan(0.5 * this.fovX) * H / W);
      const d = 1.05 * r / Math.sin(0.5 * Math.min(this.fovX, fovY));
      let dir = this.camera.position.clone().sub(this.controls.target);
      if (dir.lengthSq() === 0) dir.set(Math.cos(Math.PI / 6), 0, Math.sin(Math.PI / 6));
      dir.normalize().multiplyScalar(d);
      this.lookAt([c.x + dir.x, c.y + dir.y, c.z + dir.z], [c.x, c.y, c.z]);
    }
  }

  // ---- layers -------------------------------------------------------------------------------------

  class Layers {
    constructor(view, onChange) { this.view = view; this.list = []; this.onChange = onChange; }

    add(layer) {
      layer.id = this.list.length + 1;
      layer.object.visible = !!layer.visible;
      this.view.scene.add(layer.object);
      this.list.push(layer);
      return layer;
    }

    set(id, on) {
      const l = this.list.find((x) => x.id === id);
      if (!l) throw new Error('no layer ' + id);
      l.visible = !!on;
      l.object.visible = l.visible;
      const box = $('layer-' + id);
      if (box) box.checked = l.visible;
      this.view.draw();
      this.onChange();
    }

    visibleBox() {
      const box = new THREE.Box3();
      for (const l of this.list) if (l.visible && l.box) box.union(l.box);
      return box;
    }

    renderList() {
      const div = $('layer-list');
      div.textContent = '';
      for (const l of this.list) {
        const row = document.createElement('div');
        row.className = 'layer';
        const cb = document.createElement('input');
        cb.type = 'checkbox';
        cb.id = 'layer-' + l.id;
        cb.checked = l.visible;
        cb.addEventListener('change', () => this.set(l.id, cb.checked));
        const lab = document.createElement('label');
        lab.htmlFor = cb.id;
        lab.textContent = l.id + '  ' + l.label;
        lab.title = l.title || l.label;
        const counts = document.createElement('span');
        counts.className = 'counts';
        counts.textContent = l.counts || '';
        row.append(cb, lab, counts);
        div.append(row);
      }
    }
  }

  function meshObject(g) { return new THREE.Mesh(g, meshMaterial); }

  function countsText(h) { return h.vertices.toLocaleString('en') + ' v, ' + h.faces.toLocaleString('en') + ' f'; }

  function addMeshLayers(layers, info, payloads) {
    const src = payloads[0];
    info.meshes.forEach((m, i) => {
      const p = payloads[i];
      if (!p) return;
      const g = soupGeometry(p.arrays.position, p.arrays.index, null);
      paint(g, fileColors(p.arrays));
      layers.add({ kind: 'mesh', label: m.name, object: meshObject(g), visible: i === 0, box: g.boundingBox,
                   vertices: p.header.vertices, faces: p.header.faces, counts: countsText(p.header), mesh: i });
      if (i === 0 || !p.arrays.label || !src) return;
      // The difference: this mesh by its labels, and the source faces that lost a vertex in red.
      const label = p.arrays.label, sl = p.arrays.source_label;
      const dg = soupGeometry(p.arrays.position, p.arrays.index, null);
      paint(dg, (v) => LABELS[label[v]].color);
      const group = new THREE.Group();
      group.add(meshObject(dg));
      // The source as it was where the edit changed it: faces that lost a vertex solid red, faces whose
      // vertices all moved as a wireframe (the surface before the edit, e.g. under a deformation or a
      // hole that was closed).
      const removed = [], moved = [], si = src.arrays.index;
      for (let f = 0; f < si.length / 3; ++f) {
        const a = sl[si[3 * f]], b = sl[si[3 * f + 1]], c = sl[si[3 * f + 2]];
        if (a === 2 || b === 2 || c === 2) removed.push(f);
        else if (a && b && c) moved.push(f);
      }
      if (removed.length) {
        const rg = soupGeometry(src.arrays.position, si, removed);
        paint(rg, () => REMOVED.color);
        group.add(meshObject(rg));
      }
      if (moved.length) {
        const wire = new THREE.WireframeGeometry(soupGeometry(src.arrays.position, si, moved));
        group.add(new THREE.LineSegments(wire, new THREE.LineBasicMaterial({ color: SOURCE_MOVED.hex })));
      }
      layers.add({ kind: 'diff', label: 'difference: ' + m.name, title: m.diff ? m.diff.summary : '', object: group,
                   visible: false, box: dg.boundingBox, vertices: p.header.vertices, faces: p.header.faces,
                   counts: m.diff ? m.diff.moved + ' mv ' + m.diff.added + ' add ' + m.diff.removed + ' rm ' +
                   m.diff.painted + ' pt' : '', mesh: i, diff: m.diff });
    });
  }

  // ---- the gradient layer -------------------------------------------------------------------------

  class Gradient {
    constructor(layers, info, payload) {
      this.info = info;
      this.p = payload;
      this.mag = payload.arrays.grad_mag;
      this.scale0 = info.ramp_scale > 0 ? info.ramp_scale : 1;
      this.scale = this.scale0;
      this.geom = soupGeometry(payload.arrays.position, payload.arrays.index, null);
      const what = info.mode === 'color' ? '|dL/dcolour|' : '|dL/dV|';
      this.layer = layers.add({ kind: 'grad', label: 'gradient ' + what + ': ' + info.name, object: meshObject(this.geom),
                                visible: false, box: this.geom.boundingBox, vertices: payload.header.vertices,
                                faces: payload.header.faces, counts: countsText(payload.header) });
      this.arrows = new THREE.Group();
      if (payload.arrays.grad)
        this.arrowLayer = layers.add({ kind: 'arrows', label: 'gradient arrows', object: this.arrows, visible: false,
                                       box: null, counts: '' });
      this.recolor();
      this.rebuildArrows(200);
      this.panel(layers);
    }

    recolor() {
      const mag = this.mag, s = this.scale;
      paint(this.geom, (v) => viridis(mag[v] / s));
      const stops = VIRIDIS.map((c, i) => 'rgb(' + c.map((x) => Math.round(x * 255)).join(',') + ') ' + (i * 25) + '%');
      $('ramp-bar').style.background = 'linear-gradient(to right, ' + stops.join(', ') + ')';
      $('ramp-value').textContent = s.toExponential(2);
    }

    // The k largest |dL/dV| as arrows along -dL/dV (where a descent step moves the vertex), lengths
    // proportional to the magnitude, the largest 6 % of the mesh's diagonal.
    rebuildArrows(k) {
      this.arrows.children.slice().forEach((c) => this.arrows.remove(c));
      const G = this.p.arrays.grad;
      if (!G) return;
      const pos = this.p.arrays.position, mag = this.mag, n = mag.length;
      const order = Array.from({ length: n }, (_, i) => i).filter((i) => mag[i] > 0 && isFinite(mag[i]));
      order.sort((a, b) => mag[b] - mag[a]);
      const top = order.slice(0, Math.max(0, k | 0));
      if (!top.length) return;
      const diag = this.geom.boundingBox.getSize(new THREE.Vector3()).length(), max = mag[top[0]];
      for (const i of top) {
        const d = new THREE.Vector3(-G[3 * i], -G[3 * i + 1], -G[3 * i + 2]);
        if (d.lengthSq() === 0) continue;
        d.normalize();
        const len = 0.06 * diag * mag[i] / max;
        const o = new THREE.Vector3(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]);
        this.arrows.add(new THREE.ArrowHelper(d, o, len, ARROW_COLOR, 0.3 * len, 0.15 * len));
      }
      if (this.arrowLayer) this.arrowLayer.counts = top.length + ' arrows';
    }

    panel(layers) {
      $('grad-panel').hidden = false;
      const inf = this.info;
      $('grad-info').textContent = inf.name + ': ' + inf.mode + ' gradient, ' + inf.vertices.toLocaleString('en') +
        ' vertices; colour = viridis of grad_mag / ramp top (mneu grad\'s scale ' + this.scale0.toExponential(2) + ')';
      $('ramp-scale').addEventListener('input', (e) => {
        this.scale = this.scale0 * Math.pow(10, Number(e.target.value));
        this.recolor();
        layers.view.draw();
      });
      $('arrow-count').addEventListener('change', (e) => {
        this.rebuildArrows(Number(e.target.value));
        layers.renderList();
        layers.view.draw();
      });
      if (!this.p.arrays.grad) $('arrow-count').disabled = true;
      gradTable(inf.report, inf.report_file);
    }
  }

  function cell(tr, text, tag) {
    const c = document.createElement(tag || 'td');
    c.textContent = text;
    tr.append(c);
    return c;
  }

  // The parameter-norm table of `mneu grad --json`.
  function gradTable(report, file) {
    const div = $('grad-table');
    if (!report) {
      div.innerHTML = '<p class="hint">No parameter table: give the JSON that <code>mneu grad --json</code> printed ' +
        '(--grad-json, or beside the PLY with .json).</p>';
      return;
    }
    const rows = report.params, t = document.createElement('table');
    let max = 0, total = 0;
    for (const r of rows) { max = Math.max(max, r.grad_norm); total += r.grad_norm * r.grad_norm; }
    const h = document.createElement('tr');
    ['parameter', 'shape', '|param|', '|dL/dp|', ''].forEach((x) => cell(h, x, 'th'));
    t.append(h);
    for (const r of rows) {
      const tr = document.createElement('tr');
      cell(tr, r.name);
      cell(tr, r.shape[0] + 'x' + r.shape[1]);
      cell(tr, r.norm.toExponential(2));
      cell(tr, r.grad_norm.toExponential(2) + (r.finite ? '' : ' NaN/Inf'));
      const bar = document.createElement('span');
      bar.className = 'bar';
      bar.style.width = (max > 0 ? Math.round(50 * r.grad_norm / max) : 0) + 'px';
      cell(tr, '').append(bar);
      if (!r.finite) tr.className = 'error';
      t.append(tr);
    }
    const tr = document.createElement('tr');
    cell(tr, 'total'); cell(tr, ''); cell(tr, ''); cell(tr, Math.sqrt(total).toExponential(2)); cell(tr, '');
    t.append(tr);
    div.textContent = '';
    const loss = report.loss ? Object.entries(report.loss).map(([k, v]) => k + ' ' + Number(v).toExponential(3)).join(', ') : '';
    const p = document.createElement('p');
    p.className = 'hint';
    p.textContent = (file ? file + ': ' : '') + (loss ? 'loss ' + loss : '');
    div.append(p, t);
  }

  // ---- legend, metrics, renders -----------------------------------------------------------------

  function legend(layers) {
    const div = $('legend');
    div.textContent = '';
    const diff = layers.list.find((l) => l.kind === 'diff' && l.visible);
    if (!diff) return;
    const d = diff.diff || {};
    const counts = [d.unchanged, d.moved, d.added, d.painted];
    LABELS.forEach((l, i) => swatchRow(div, l.color, l.name + (counts[i] !== undefined ? ': ' + counts[i] : '')));
    swatchRow(div, REMOVED.color, REMOVED.name + (d.removed !== undefined ? ': ' + d.removed : ''));
    swatchRow(div, SOURCE_MOVED.color, SOURCE_MOVED.name + (d.source_moved !== undefined ? ': ' + d.source_moved : ''));
  }

  function swatchRow(div, color, text) {
    const row = document.createElement('div'), sw = document.createElement('span');
    sw.className = 'swatch';
    sw.style.background = 'rgb(' + color.map((x) => Math.round(x * 255)).join(',') + ')';
    row.append(sw, document.createTextNode(text));
    div.append(row);
  }

  function fmt(v) {
    if (typeof v === 'number') return Number.isInteger(v) ? String(v) : Math.abs(v) >= 1e-2 && Math.abs(v) < 1e4 ? v.toFixed(3) : v.toExponential(3);
    if (typeof v === 'boolean' || typeof v === 'string') return String(v);
    return Array.isArray(v) && v.every((x) => typeof x !== 'object') ? v.map(fmt).join(', ') : null;
  }

  // A metrics object as tables: its scalars, then every array of objects (the demo's edits) as rows.
  function metricsTables(div, m) {
    const t = document.createElement('table');
    for (const [k, v] of Object.entries(m)) {
      const s = fmt(v);
      if (s === null) continue;
      const tr = document.createElement('tr');
      cell(tr, k); cell(tr, s);
      t.append(tr);
    }
    div.append(t);
    for (const [k, v] of Object.entries(m)) {
      if (!Array.isArray(v) || !v.length || typeof v[0] !== 'object') continue;
      for (const row of v) {
        const title = document.createElement('div');
        title.className = 'group-title';
        title.textContent = k + ': ' + (row.edit || row.name || '');
        const tt = document.createElement('table');
        for (const [kk, vv] of Object.entries(row)) {
          const s = fmt(vv);
          if (s === null || kk === 'edit') continue;
          const tr = document.createElement('tr');
          cell(tr, kk); cell(tr, s);
          tt.append(tr);
        }
        div.append(title, tt);
      }
    }
  }

  function figure(caption, src, camera, view) {
    const fig = document.createElement('figure'), img = document.createElement('img'), cap = document.createElement('figcaption');
    cap.textContent = caption;
    if (src) img.src = src;
    if (camera) {
      img.classList.add('has-camera');
      img.title = 'click: put the mesh view at this camera';
      img.addEventListener('click', () => view.setCameraState(camera));
    }
    fig.append(img, cap);
    return { fig: fig, img: img, cap: cap };
  }

  function reportImages(images, view) {
    const div = $('renders');
    let group = null;
    for (const im of images) {
      if (im.group !== group) {
        group = im.group;
        const t = document.createElement('div');
        t.className = 'group-title';
        t.textContent = group;
        div.append(t);
      }
      const f = figure(im.caption + ' (' + im.width + 'x' + im.height + ')', 'data:image/png;base64,' + im.data, im.camera, view);
      f.img.dataset.name = im.name;
      div.append(f.fig);
    }
  }

  class Renders {
    constructor(view, models, limits) {
      this.view = view;
      this.models = models;
      this.max = limits.max_render;
      this.results = [];
      $('render-panel').hidden = false;
      const sel = $('render-size');
      for (const w of [128, 192, 256, 384, 512, 768, 1024, 2048, 4096])
        if (w <= this.max) sel.append(new Option(String(w), String(w), w === 256, w === 256));
      sel.addEventListener('change', () => this.showDims());
      view.onDraw = () => this.showDims();
      $('render-btn').addEventListener('click', () => this.start());
      // The column is there from the start, so that the mesh view keeps its size (and the renders its aspect).
      const hint = document.createElement('p');
      hint.className = 'hint';
      hint.textContent = 'Renders of this view appear here ("Render this view", key r); a click on one puts the ' +
        'mesh view back at its camera.';
      $('renders').append(hint);
      if (!models.length) {
        $('render-btn').disabled = true;
        $('render-dims').textContent = 'no model given';
      }
    }

    dims() {
      const w = Number($('render-size').value), [W, H] = this.view.size();
      return [w, Math.min(this.max, Math.max(1, Math.round(w * H / W)))];
    }

    showDims() {
      if (!this.models.length) return;
      const [w, h] = this.dims();
      $('render-dims').textContent = w + ' x ' + h;
    }

    // One job per model from the current camera; progress from the server until each is done.
    async start() {
      const [w, h] = this.dims(), cam = this.view.cameraState(w, h);
      $('render-btn').disabled = true;
      const prog = $('render-progress');
      prog.textContent = '';
      const div = $('renders');
      div.textContent = '';
      const tag = (k) => this.models.length === 2 ? (k === 0 ? 'before: ' : 'after: ') : '';
      const jobs = this.models.map((m, k) => {
        const bar = document.createElement('progress');
        bar.max = 1;
        bar.value = 0;
        const line = document.createElement('div');
        line.className = 'hint';
        line.textContent = tag(k) + m.name;
        prog.append(line, bar);
        const f = figure(tag(k) + m.name + ' ' + w + 'x' + h, null, cam, this.view);
        f.img.id = 'render-' + k;
        div.append(f.fig);
        const r = { model: k, width: w, height: h, state: 'queued', error: null, img: f.img };
        this.results[k] = r;
        return this.run(k, cam, bar, f, r);
      });
      await Promise.all(jobs);
      $('render-btn').disabled = false;
    }

    async run(k, cam, bar, f, r) {
      try {
        const res = await fetchOk('api/render', { method: 'POST', headers: { 'Content-Type': 'application/json' },
                                                   body: JSON.stringify({ model: k, camera: cam }) });
        const id = (await res.json()).job;
        for (;;) {
          const s = await (await fetchOk('api/render/' + id)).json();
          bar.value = s.total ? s.done / s.total : 0;
          r.state = s.state;
          if (s.state === 'done') {
            await new Promise((ok, fail) => {
              f.img.onload = ok;
              f.img.onerror = () => fail(new Error('the image did not load'));
              f.img.src = 'api/render/' + id + '/image';
            });
            f.cap.textContent += ' in ' + s.seconds.toFixed(1) + ' s';
            return;
          }
          if (s.state === 'error' || s.state === 'cancelled') throw new Error(s.error || s.state);
          await new Promise((ok) => setTimeout(ok, 200));
        }
      } catch (e) {
        r.state = 'error';
        r.error = e.message;
        f.cap.textContent += ': ' + e.message;
        f.cap.className = 'error';
        status('render failed: ' + e.message, true);
      }
    }
  }

  function status(text, error) {
    const s = $('status');
    s.textContent = text;
    s.className = error ? 'error' : '';
  }

  // ---- start ----------------------------------------------------------------------------------------

  async function main() {
    const el = $('mneu-data');
    const source = el ? embeddedSource(JSON.parse(el.textContent)) : serverSource();
    const info = await source.scene();
    document.title = info.title || 'mneu view';
    $('title').textContent = info.title || 'mneu view';
    const view = new View($('view'), info.frame.scale_mat);
    const layers = new Layers(view, () => legend(layers));
    const payloads = await Promise.all(info.meshes.map((m, i) => source.mesh(i)));
    addMeshLayers(layers, info, payloads);
    let gradient = null;
    if (info.grad) {
      const gp = await source.grad();
      if (gp) gradient = new Gradient(layers, info.grad, gp);
      if (gradient && !info.meshes.length) layers.set(gradient.layer.id, true);
    }
    layers.renderList();
    let renders = null;
    if (info.mode === 'server') renders = new Renders(view, info.models, info.limits);
    if (info.metrics) { $('metrics-panel').hidden = false; metricsTables($('metrics'), info.metrics); }
    if (info.images) reportImages(info.images, view);
    if (info.omitted && info.omitted.length)
      status('not embedded (over the report\'s size cap; open them with mneu view): ' + info.omitted.map((o) => o.name).join(', '), true);
    view.orbitView();
    $('frame-btn').addEventListener('click', () => view.frame(layers.visibleBox()));
    $('home-btn').addEventListener('click', () => view.orbitView());
    window.addEventListener('keydown', (e) => {
      if (e.target.tagName === 'INPUT' || e.target.tagName === 'SELECT') return;
      const n = Number(e.key);
      if (n >= 1 && n <= layers.list.length) layers.set(n, !layers.list[n - 1].visible);
      else if (e.key === 'f') view.frame(layers.visibleBox());
      else if (e.key === 'h') view.orbitView();
      else if (e.key === 'r' && renders && !$('render-btn').disabled) renders.start();
    });
    $('hud').textContent = (info.meshes.length ? info.meshes.length + ' mesh(es)' : '') +
      (info.models && info.models.length ? ', ' + info.models.length + ' model(s)' : '') + ' - world frame, z up';
    return { info: info, view: view, layers: layers, gradient: gradient, renders: renders, payloads: payloads };
  }

  // The page's test hook (tests/browser/): state and actions a test reads and drives from the page.
  const ready = main().catch((e) => { status('error: ' + e.message, true); throw e; });
  window.mneuView = {
    ready: ready.then(() => true),
    mode: () => ready.then((s) => s.info.mode),
    layers: () => ready.then((s) => s.layers.list.map((l) => ({ id: l.id, kind: l.kind, label: l.label, visible: l.visible,
                                                                 objectVisible: l.object.visible, vertices: l.vertices,
                                                                 faces: l.faces, mesh: l.mesh }))),
    setLayer: (id, on) => ready.then((s) => s.layers.set(id, on)),
    setViewSize: (w, h) => ready.then((s) => s.view.setFixedSize(w, h)),
    lookAt: (eye, target, fovX) => ready.then((s) => s.view.lookAt(eye, target, fovX)),
    camera: () => ready.then((s) => s.view.cameraState()),
    renders: () => ready.then((s) => (s.renders ? s.renders.results : []).map((r) => ({
      model: r.model, width: r.width, height: r.height, state: r.state, error: r.error,
      naturalWidth: r.img.naturalWidth, naturalHeight: r.img.naturalHeight, complete: r.img.complete }))),
    images: () => ready.then(() => Array.from(document.querySelectorAll('#renders img')).map((i) => ({
      name: i.dataset.name || i.id, naturalWidth: i.naturalWidth, naturalHeight: i.naturalHeight, complete: i.complete }))),
    status: () => $('status').textContent,
    // The centre of the display-frame vertices of mesh i that the edit changed (label not 'unchanged'),
    // or with label `label` when given; null when there are none.
    changedCentre: (i, label) => ready.then((s) => {
      const p = s.payloads[i], lab = p && p.arrays.label;
      if (!lab) return null;
      const pos = p.arrays.position, c = [0, 0, 0];
      let n = 0;
      for (let v = 0; v < lab.length; ++v)
        if (label === undefined ? lab[v] !== 0 : lab[v] === label) {
          c[0] += pos[3 * v]; c[1] += pos[3 * v + 1]; c[2] += pos[3 * v + 2]; ++n;
        }
      return n ? c.map((x) => x / n) : null;
    }),
  };
})();
