// msk view: places what msk computed (msk/report/view_scene.py) in meshcat's scene and draws the player.
// Every number drawn comes from the page's msk-data block; nothing is computed here but interpolation-free
// look-ups (the frame at a time, the pose of the slider values) and the cylinders between path points.
(function () {
  "use strict";
  performance.mark("msk-start");
  const D = JSON.parse(document.getElementById("msk-data").textContent);
  const THREE = MeshCat.THREE;

  function bytes(s) {
    const bin = atob(s);
    const u = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
    return u;
  }
  function arr(spec) {
    const b = bytes(spec.b64).buffer;
    if (spec.dtype === "f4") return new Float32Array(b);
    if (spec.dtype === "f8") return new Float64Array(b);
    if (spec.dtype === "i2") return new Int16Array(b);
    throw new Error("msk view: unknown array type " + spec.dtype);
  }
  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  }

  const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  viewer.renderer.shadowMap.enabled = false;  // nothing casts a shadow; skips the shadow passes
  for (const c of D.commands) viewer.handle_command_bytearray(bytes(c));
  // meshcat's 20 m floor grid, under the robot and hidden (the Controls panel shows it again)
  viewer.scene_tree.find(["Grid"]).object.position.set(0, 0, D.camera.floor);
  viewer.set_property(["Grid"], "visible", false);
  // a light background, so that every colour of the force map stands out
  viewer.set_property(["Background"], "top_color", [0.98, 0.98, 0.99]);
  viewer.set_property(["Background"], "bottom_color", [0.78, 0.8, 0.83]);
  // meshcat's world axes (0.5 m) sized to the robot
  const axes = D.camera.axes / 0.5;
  viewer.scene_tree.find(["Axes"]).object.scale.set(axes, axes, axes);

  const nj = D.n_joints, N = D.n_frames, P = D.n_points;
  const pos = arr(D.position), qua = arr(D.quaternion);
  const paths = arr(D.paths), step = D.path_step, off0 = D.path_offset;
  const nodes = [], gnodes = [];
  for (let j = 0; j < nj; j++) nodes.push(viewer.scene_tree.find(["msk", "robot", "j" + j]).object);
  let gpos = null, gqua = null;
  if (D.ghost) {
    gpos = arr(D.ghost.position);
    gqua = arr(D.ghost.quaternion);
    for (let j = 0; j < nj; j++) gnodes.push(viewer.scene_tree.find(["msk", "ghost", "j" + j]).object);
  }
  const forces = D.forces ? arr(D.forces) : null;
  const nm = D.muscles.length;

  // muscles: one instanced cylinder per path segment, a ball at each anchor
  const cyl = new THREE.CylinderGeometry(1, 1, 1, 10, 1, false);
  const ballGeom = new THREE.SphereGeometry(D.anchor_radius, 14, 10);
  const muscles = [];
  let offset = 0;
  for (const m of D.muscles) {
    const mat = new THREE.MeshLambertMaterial({ color: m.color });
    const mesh = new THREE.InstancedMesh(cyl, mat, m.points - 1);
    mesh.frustumCulled = false;
    viewer.set_object(["msk", "muscles", m.name, "path"], mesh);
    const bmat = new THREE.MeshBasicMaterial({ color: m.color });
    const balls = [new THREE.Mesh(ballGeom, bmat), new THREE.Mesh(ballGeom, bmat)];
    viewer.set_object(["msk", "muscles", m.name, "origin"], balls[0]);
    viewer.set_object(["msk", "muscles", m.name, "insertion"], balls[1]);
    muscles.push({ name: m.name, mesh: mesh, mat: mat, bmat: bmat, balls: balls, off: offset, n: m.points });
    offset += m.points;
  }

  const up = new THREE.Vector3(0, 1, 0), a = new THREE.Vector3(), b = new THREE.Vector3();
  const d = new THREE.Vector3(), mid = new THREE.Vector3(), sc = new THREE.Vector3();
  const q = new THREE.Quaternion(), M = new THREE.Matrix4();
  function point(k, i, out) {
    const o = (k * P + i) * 3;
    return out.set(paths[o] * step + off0[0], paths[o + 1] * step + off0[1], paths[o + 2] * step + off0[2]);
  }
  const cmap = (D.colormap || []).map((c) => new THREE.Color(c));
  const grey = new THREE.Color("#9a9a9a");
  function forceColor(f) {
    if (!isFinite(f) || !cmap.length) return grey;
    const [lo, hi] = D.force_range;
    const x = Math.min(1, Math.max(0, (f - lo) / (hi - lo)));
    return cmap[Math.round(x * (cmap.length - 1))];
  }

  let frame = -1;
  function setFrame(k) {
    k = Math.max(0, Math.min(N - 1, k | 0));
    frame = k;
    for (let j = 0; j < nj; j++) {
      const o = (k * nj + j) * 3, r = (k * nj + j) * 4;
      nodes[j].position.set(pos[o], pos[o + 1], pos[o + 2]);
      nodes[j].quaternion.set(qua[r], qua[r + 1], qua[r + 2], qua[r + 3]);
      if (gpos) {
        gnodes[j].position.set(gpos[o], gpos[o + 1], gpos[o + 2]);
        gnodes[j].quaternion.set(gqua[r], gqua[r + 1], gqua[r + 2], gqua[r + 3]);
      }
    }
    const rad = D.muscle_radius;
    muscles.forEach((m, i) => {
      for (let s = 0; s < m.n - 1; s++) {
        point(k, m.off + s, a);
        point(k, m.off + s + 1, b);
        d.subVectors(b, a);
        const len = d.length();
        mid.addVectors(a, b).multiplyScalar(0.5);
        if (len > 0) q.setFromUnitVectors(up, d.multiplyScalar(1 / len)); else q.identity();
        sc.set(rad, Math.max(len, 1e-9), rad);
        M.compose(mid, q, sc);
        m.mesh.setMatrixAt(s, M);
      }
      m.mesh.instanceMatrix.needsUpdate = true;
      point(k, m.off, m.balls[0].position);
      point(k, m.off + m.n - 1, m.balls[1].position);
      if (forces) {
        const c = forceColor(forces[k * nm + i]);
        m.mat.color.copy(c);
        m.bmat.color.copy(c);
      }
    });
    viewer.set_dirty();
  }

  // ---- camera: looking at the robot -------------------------------------------------------------------
  const cam = viewer.camera;
  viewer.scene.updateMatrixWorld(true);
  const holder = cam.parent;
  // msk's points are in the scene's frame (z up), which meshcat turns to three.js' y-up world
  const world = (p) => viewer.scene.localToWorld(new THREE.Vector3().fromArray(p));
  cam.position.copy(holder.worldToLocal(world(D.camera.eye)));
  viewer.controls.target.copy(holder.worldToLocal(world(D.camera.target)));
  viewer.controls.update();

  // ---- the panels ---------------------------------------------------------------------------------------
  const info = document.getElementById("msk-info");
  info.appendChild(el("h1", {}, D.title));
  for (const line of D.info) info.appendChild(el("p", {}, line));
  if (D.cloud_legend) {
    const lg = el("p", { id: "msk-legend" });
    const colors = ["#e6550d", "#31a354", "#756bb1", "#3182bd", "#de2d26", "#636363"];
    D.cloud_legend.forEach((name, i) => {
      const s = el("span");
      const sw = el("i");
      sw.style.background = colors[i % colors.length];
      s.appendChild(sw);
      s.appendChild(document.createTextNode("end of " + name));
      lg.appendChild(s);
    });
    info.appendChild(lg);
  }
  if (D.force_range) {
    const bar = el("div", { id: "msk-colorbar" });
    bar.appendChild(el("div", {}, "measured muscle force [N]"));
    const ramp = el("div", { class: "ramp" });
    ramp.style.background = "linear-gradient(to right, " + D.colormap.join(", ") + ")";
    bar.appendChild(ramp);
    const ticks = el("div", { class: "ticks" });
    const [lo, hi] = D.force_range;
    for (let i = 0; i <= 4; i++) ticks.appendChild(el("span", {}, (+(lo + (hi - lo) * i / 4).toPrecision(3)).toString()));
    bar.appendChild(ticks);
    bar.appendChild(el("div", {}, "grey: no reading"));
    document.body.appendChild(bar);
  }

  const state = { time: 0, playing: false, speed: 1, sliders: [] };
  let times = null;
  const ui = {};

  if (D.kind === "robot") {
    // one slider per degree of freedom; the pose is the precomputed one of the slider values
    const box = el("div", { id: "msk-sliders" });
    box.appendChild(el("div", {}, "joint sliders (poses computed by msk)"));
    const strides = [];
    let s = 1;
    for (let i = D.dofs.length - 1; i >= 0; i--) { strides[i] = s; s *= D.dofs[i].values.length; }
    const starts = [];
    let acc = 1;
    for (const dof of D.dofs) { starts.push(acc); acc += dof.values.length; }
    const inputs = [];
    D.dofs.forEach((dof, i) => {
      const lab = el("label");
      lab.appendChild(el("span", {}, dof.label));
      const inp = el("input", { type: "range", min: "0", max: String(dof.values.length - 1), step: "1",
                                value: String(dof.neutral), "data-dof": String(i) });
      const val = el("span", {}, dof.values[dof.neutral].toFixed(3));
      inp.addEventListener("input", () => {
        if (D.mode === "lines") {
          inputs.forEach((o, j) => { if (j !== i) { o.inp.value = String(D.dofs[j].neutral); o.val.textContent = D.dofs[j].values[D.dofs[j].neutral].toFixed(3); } });
        }
        val.textContent = dof.values[+inp.value].toFixed(3);
        applySliders();
      });
      lab.appendChild(inp);
      lab.appendChild(val);
      box.appendChild(lab);
      inputs.push({ inp: inp, val: val });
    });
    document.body.appendChild(box);
    function sliderFrame() {
      const idx = inputs.map((o) => +o.inp.value);
      if (D.mode === "grid") return idx.reduce((k, v, i) => k + v * strides[i], 0);
      for (let i = 0; i < idx.length; i++) if (idx[i] !== D.dofs[i].neutral) return starts[i] + idx[i];
      return 0;
    }
    function applySliders() { setFrame(sliderFrame()); }
    ui.setSliders = function (idx) {
      idx.forEach((v, i) => { inputs[i].inp.value = String(v); inputs[i].val.textContent = D.dofs[i].values[v].toFixed(3); });
      applySliders();
      return frame;
    };
    applySliders();
  } else {
    times = arr(D.times);
    const t0 = times[0], t1 = times[N - 1];
    const bar = el("div", { id: "msk-bar" });
    const play = el("button", { id: "msk-play", type: "button" }, "play");
    const speed = el("select", { id: "msk-speed", title: "playback speed" });
    for (const v of [0.1, 0.25, 0.5, 1, 2, 4, 10]) {
      const o = el("option", { value: String(v) }, v + "x");
      if (v === 1) o.selected = true;
      speed.appendChild(o);
    }
    const line = el("div", { id: "msk-timeline" });
    const evs = el("div", { id: "msk-events" });
    const slider = el("input", { id: "msk-time", type: "range", min: String(t0), max: String(t1), step: "any",
                                 value: String(t0) });
    line.appendChild(evs);
    line.appendChild(slider);
    const label = el("span", { id: "msk-tlabel" }, "");
    bar.appendChild(play);
    bar.appendChild(speed);
    bar.appendChild(line);
    bar.appendChild(label);
    document.body.appendChild(bar);
    const colors = { inject: "#d62728", fault: "#8b0000", rep: "#555555", warn: "#ff9900" };
    for (const e of D.events || []) {
      const m = el("div", { title: e.t.toFixed(3) + " s: " + e.label, "data-kind": e.kind });
      m.style.left = (t1 > t0 ? 100 * (e.t - t0) / (t1 - t0) : 0) + "%";
      m.style.background = colors[e.kind] || "#333";
      m.addEventListener("click", () => { pause(); seek(e.t); });
      evs.appendChild(m);
    }
    function frameAt(t) {
      let lo = 0, hi = N - 1;
      if (t <= times[0]) return 0;
      while (lo < hi) { const c = (lo + hi + 1) >> 1; if (times[c] <= t) lo = c; else hi = c - 1; }
      return lo;
    }
    function seek(t) {
      state.time = Math.min(t1, Math.max(t0, t));
      slider.value = String(state.time);
      label.textContent = state.time.toFixed(2) + " / " + t1.toFixed(2) + " s";
      const k = frameAt(state.time);
      if (k !== frame) setFrame(k);
    }
    let last = null;
    function tick(now) {
      if (!state.playing) return;
      if (last !== null) seek(state.time + (now - last) / 1000 * state.speed);
      last = now;
      if (state.time >= t1) { pause(); return; }
      requestAnimationFrame(tick);
    }
    function startPlay() {
      if (state.time >= t1) seek(t0);
      state.playing = true;
      play.textContent = "pause";
      last = null;
      requestAnimationFrame(tick);
    }
    function pause() {
      state.playing = false;
      play.textContent = "play";
      history.replaceState(null, "", "#t=" + state.time.toFixed(3));
    }
    play.addEventListener("click", () => { if (state.playing) pause(); else startPlay(); });
    speed.addEventListener("change", () => { state.speed = +speed.value; });
    slider.addEventListener("input", () => { if (state.playing) pause(); seek(+slider.value); });
    function fromHash() {
      const m = /(?:^#|&)t=([-+0-9.eE]+)/.exec(location.hash);
      return m && isFinite(+m[1]) ? +m[1] : null;
    }
    window.addEventListener("hashchange", () => { const t = fromHash(); if (t !== null) { state.playing = false; play.textContent = "play"; seek(t); } });
    ui.seek = seek;
    ui.pause = pause;
    ui.play = startPlay;
    const t = fromHash();
    seek(t === null ? t0 : t);
    if (t === null) startPlay();
  }

  performance.mark("msk-ready");
  // ---- what a test (or a curious user's console) can ask -------------------------------------------
  let firstFrame = null;
  const render = viewer.render.bind(viewer);
  viewer.render = function () {
    render();
    if (firstFrame === null) firstFrame = performance.now();
  };
  function show(part, on) {
    const node = viewer.scene_tree.find(["msk", part]);
    node.object.visible = on;
    viewer.set_dirty();
  }
  window.mskView = {
    data: D,
    viewer: viewer,
    get frame() { return frame; },
    get time() { return state.time; },
    get frameTime() { return times ? times[frame] : null; },
    get playing() { return state.playing; },
    get firstFrameMs() { return firstFrame; },
    setFrame: setFrame,
    seek: (t) => { if (ui.pause) ui.pause(); ui.seek(t); return frame; },
    setSliders: (idx) => ui.setSliders(idx),
    show: show,
    // world position [m] of muscle i's path point j in the current frame (as msk computed it)
    pathPoint: (i, j) => point(frame, muscles[i].off + j, new THREE.Vector3()).toArray(),
    jointOrigin: (j) => { const o = frame * nj * 3 + j * 3; return [pos[o], pos[o + 1], pos[o + 2]]; },
    camera: () => {
      cam.updateMatrixWorld(true);
      const r = viewer.renderer.domElement.getBoundingClientRect();
      const root = viewer.scene_tree.find(["msk"]).object;
      root.updateMatrixWorld(true);
      // model: msk's root frame (z up) -> three.js world (meshcat turns its scene to three.js' y up)
      return { projection: cam.projectionMatrix.toArray(), view: cam.matrixWorldInverse.toArray(),
               model: root.matrixWorld.toArray(), left: r.left, top: r.top, width: r.width, height: r.height };
    },
  };
})();
