// spacearm monitor: the 3D view (three.js, vendored). An ES module; no inline code (CSP).
//
// The robot comes from GET /api/scene (the URDF's tree and <visual> shapes, see scene.py); the
// link poses are computed here, per drawn frame, from the logged base pose and joint angles
// (forward kinematics over the URDF tree: origin, then the rotation about the joint axis), so
// neither the real-time run nor the monitor process pays for drawing. World frame: the run's
// inertial frame, z up; lengths in m.
//
// window.spacearmView = { setScene(payload), addRows(columns, rows), setTime(t), ... } is
// driven by app.js (live) and replay.js (replay).
import * as THREE from "./vendor/three/three.module.js";
import { OrbitControls } from "./vendor/three/addons/OrbitControls.js";

const DEFAULT_BASE = 0xc8a24a;   // gold foil
const DEFAULT_LINK = 0xa9b4c2;
const PATH_MAX = 20000;

function hexColor(s) { return new THREE.Color(s); }

class RobotModel {
  // One drawn robot (one run): link groups, visuals, skeleton, base axes, targets, path, CoM.
  constructor(desc, robotIndex, color, overlay, view, order) {
    const robotIndexOrder = order || 0;
    this.desc = desc;
    this.color = color;
    this.group = new THREE.Group();
    this.links = {};                // name -> Object3D (world pose set per frame)
    this.world = {};                // name -> Matrix4 (world pose of the link frame)
    this.origins = [];              // per joint: Matrix4 of its URDF origin
    const tint = overlay ? hexColor(color) : null;
    const body = new THREE.Group();
    this.body = body;
    this.group.add(body);
    for (const name of Object.keys(desc.links)) {
      const g = new THREE.Group();
      g.matrixAutoUpdate = false;
      body.add(g);
      this.links[name] = g;
      this.world[name] = new THREE.Matrix4();
      for (const v of desc.links[name].visuals) {
        const isBase = name === desc.root;
        let c = v.rgba ? new THREE.Color(v.rgba[0], v.rgba[1], v.rgba[2])
          : new THREE.Color(isBase ? DEFAULT_BASE : DEFAULT_LINK);
        if (tint) c = isBase ? tint.clone().lerp(new THREE.Color(0xffffff), 0.55) : tint;
        const opacity = overlay ? (isBase ? 0.28 : 1) : (v.rgba ? v.rgba[3] : (isBase ? 0.9 : 1));
        const mat = new THREE.MeshStandardMaterial({
          color: c, metalness: isBase ? 0.35 : 0.15, roughness: 0.55,
          transparent: opacity < 1, opacity: opacity, depthWrite: opacity >= 0.5,
          // overlaid runs in the same pose: the earlier run wins cleanly (no z-fighting)
          polygonOffset: overlay, polygonOffsetFactor: overlay ? robotIndexOrder : 0,
          polygonOffsetUnits: overlay ? 4 * robotIndexOrder : 0,
        });
        const holder = new THREE.Group();
        holder.position.set(v.xyz[0], v.xyz[1], v.xyz[2]);
        holder.rotation.set(v.rpy[0], v.rpy[1], v.rpy[2], "ZYX");
        g.add(holder);
        const geo = v.geometry;
        if (geo.type === "box") {
          holder.add(new THREE.Mesh(new THREE.BoxGeometry(geo.size[0], geo.size[1], geo.size[2]), mat));
        } else if (geo.type === "cylinder") {
          const cg = new THREE.CylinderGeometry(geo.radius, geo.radius, geo.length, 32);
          cg.rotateX(Math.PI / 2);   // three's cylinders run along y, URDF's along z
          holder.add(new THREE.Mesh(cg, mat));
        } else if (geo.type === "sphere") {
          holder.add(new THREE.Mesh(new THREE.SphereGeometry(geo.radius, 32, 16), mat));
        } else if (geo.type === "mesh") {
          holder.scale.set(geo.scale[0], geo.scale[1], geo.scale[2]);
          view.loadMesh(robotIndex, geo, mat, holder);
        }
      }
    }
    // stick-and-joint figure: a segment from each joint to its child joints, a ball per joint
    const nj = desc.joints.length;
    this.stickPos = new Float32Array(Math.max(1, nj) * 6);
    const sg = new THREE.BufferGeometry();
    sg.setAttribute("position", new THREE.BufferAttribute(this.stickPos, 3));
    const stickColor = tint || new THREE.Color(0x33414f);
    this.sticks = new THREE.LineSegments(sg, new THREE.LineBasicMaterial({ color: stickColor }));
    this.sticks.frustumCulled = false;
    this.group.add(this.sticks);
    const hasVisuals = Object.values(desc.links).some((l) => l.visuals.length);
    const jr = hasVisuals ? 0.02 : 0.035;
    this.balls = desc.joints.map((j) => {
      const m = new THREE.Mesh(new THREE.SphereGeometry(j.type === "fixed" ? jr * 0.6 : jr, 16, 8),
                               new THREE.MeshStandardMaterial({ color: stickColor }));
      this.group.add(m);
      return m;
    });
    for (const j of desc.joints) {
      const m = new THREE.Matrix4().compose(
        new THREE.Vector3(j.xyz[0], j.xyz[1], j.xyz[2]),
        new THREE.Quaternion().setFromEuler(new THREE.Euler(j.rpy[0], j.rpy[1], j.rpy[2], "ZYX")),
        new THREE.Vector3(1, 1, 1));
      this.origins.push(m);
    }
    this.axis = desc.joints.map((j) => new THREE.Vector3(j.axis[0], j.axis[1], j.axis[2]));
    // base body axes and the attitude target (ghost frame)
    const scale = view.robotSize(desc);
    this.baseAxes = new THREE.AxesHelper(0.55 * scale);
    this.baseAxes.matrixAutoUpdate = false;
    this.group.add(this.baseAxes);
    this.ghost = makeGhostFrame(0.75 * scale, overlay ? color : null);
    this.group.add(this.ghost);
    // end-effector, its target and path; CoM
    const eeColor = overlay ? hexColor(color) : new THREE.Color(0xd62728);
    this.ee = new THREE.Mesh(new THREE.SphereGeometry(0.025 * scale, 16, 8),
                             new THREE.MeshBasicMaterial({ color: eeColor }));
    this.group.add(this.ee);
    this.target = new THREE.Mesh(new THREE.SphereGeometry(0.04 * scale, 20, 10),
                                 new THREE.MeshBasicMaterial({ color: 0x30363d, wireframe: true }));
    this.group.add(this.target);
    this.pathPos = new Float32Array(PATH_MAX * 3);
    const pg = new THREE.BufferGeometry();
    pg.setAttribute("position", new THREE.BufferAttribute(this.pathPos, 3));
    pg.setDrawRange(0, 0);
    this.path = new THREE.Line(pg, new THREE.LineBasicMaterial({ color: eeColor }));
    this.path.frustumCulled = false;
    this.group.add(this.path);
    this.pathN = 0;
    this.refPos = new Float32Array(PATH_MAX * 3);
    const rg = new THREE.BufferGeometry();
    rg.setAttribute("position", new THREE.BufferAttribute(this.refPos, 3));
    rg.setDrawRange(0, 0);
    this.refPath = new THREE.Line(rg, new THREE.LineDashedMaterial({
      color: 0x30363d, dashSize: 0.02 * scale, gapSize: 0.015 * scale, transparent: true, opacity: 0.8 }));
    this.refPath.frustumCulled = false;
    this.group.add(this.refPath);
    this.refN = 0;
    this.com = makeComMarker(0.05 * scale);
    this.group.add(this.com);
    // markers show through the bodies (the CoM is usually inside the base)
    for (const o of [this.ee, this.target, this.com, this.path, this.refPath, this.baseAxes,
                     this.ghost]) {
      o.traverse((x) => { if (x.material) { x.material.depthTest = false; x.material.transparent = true; } });
      o.renderOrder = 10;
    }
    this._m = new THREE.Matrix4();
    this._r = new THREE.Matrix4();
    this._q = new THREE.Quaternion();
    this._p = new THREE.Vector3();
    this._v = new THREE.Vector3();
    this.basePos = new THREE.Vector3();
  }

  setPose(base, quatWxyz, q) {
    // forward kinematics: the world matrix of every link frame
    const d = this.desc;
    this._q.set(quatWxyz[1], quatWxyz[2], quatWxyz[3], quatWxyz[0]).normalize();
    this.basePos.set(base[0], base[1], base[2]);
    this.world[d.root].compose(this.basePos, this._q, new THREE.Vector3(1, 1, 1));
    d.joints.forEach((j, k) => {
      const M = this.world[j.child].copy(this.world[j.parent]).multiply(this.origins[k]);
      if (j.q >= 0) M.multiply(this._r.makeRotationAxis(this.axis[k], q[j.q] || 0));
    });
    for (const name of Object.keys(this.links)) {
      this.links[name].matrix.copy(this.world[name]);
      this.links[name].matrixWorldNeedsUpdate = true;
    }
    d.joints.forEach((j, k) => {
      const a = this._p.setFromMatrixPosition(this.world[j.parent]);
      const b = this._v.setFromMatrixPosition(this.world[j.child]);
      this.stickPos.set([a.x, a.y, a.z, b.x, b.y, b.z], 6 * k);
      this.balls[k].position.copy(b);
    });
    this.sticks.geometry.attributes.position.needsUpdate = true;
    this.baseAxes.matrix.copy(this.world[d.root]);
    this.baseAxes.matrixWorldNeedsUpdate = true;
    this.ghost.position.copy(this.basePos);
    // system centre of mass
    let M = 0;
    const c = new THREE.Vector3();
    for (const name of Object.keys(d.links)) {
      const l = d.links[name];
      if (!(l.mass > 0)) continue;
      const p = new THREE.Vector3(l.com[0], l.com[1], l.com[2]).applyMatrix4(this.world[name]);
      c.addScaledVector(p, l.mass);
      M += l.mass;
    }
    if (M > 0) this.com.position.copy(c.multiplyScalar(1 / M));
  }

  setTargets(eeRef, attRefWxyz, ee) {
    if (eeRef) { this.target.visible = true; this.target.position.set(eeRef[0], eeRef[1], eeRef[2]); }
    else this.target.visible = false;
    if (attRefWxyz) {
      this.ghost.visible = true;
      this.ghost.quaternion.set(attRefWxyz[1], attRefWxyz[2], attRefWxyz[3], attRefWxyz[0]).normalize();
    } else this.ghost.visible = false;
    if (ee) { this.ee.visible = true; this.ee.position.set(ee[0], ee[1], ee[2]); }
  }

  linkOrigins() {
    const out = {};
    for (const name of Object.keys(this.world)) {
      const p = new THREE.Vector3().setFromMatrixPosition(this.world[name]);
      out[name] = [p.x, p.y, p.z];
    }
    return out;
  }
}

function makeGhostFrame(len, color) {
  // the attitude target: three translucent arrows at the base, oriented as base_ref_q
  const g = new THREE.Group();
  const cols = color ? [color, color, color] : [0xff4040, 0x30b030, 0x4060ff];
  [[1, 0, 0], [0, 1, 0], [0, 0, 1]].forEach((dir, i) => {
    const a = new THREE.ArrowHelper(new THREE.Vector3(...dir), new THREE.Vector3(), len,
                                    cols[i], 0.12 * len, 0.06 * len);
    a.line.material.transparent = true; a.line.material.opacity = 0.5;
    a.cone.material.transparent = true; a.cone.material.opacity = 0.5;
    g.add(a);
  });
  return g;
}

function makeComMarker(r) {
  const g = new THREE.Group();
  g.add(new THREE.Mesh(new THREE.SphereGeometry(r, 20, 10),
                       new THREE.MeshBasicMaterial({ color: 0xff7f0e })));
  const pts = [-2, 0, 0, 2, 0, 0, 0, -2, 0, 0, 2, 0, 0, 0, -2, 0, 0, 2].map((v) => v * r);
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.Float32BufferAttribute(pts, 3));
  g.add(new THREE.LineSegments(geo, new THREE.LineBasicMaterial({ color: 0x7a3d00 })));
  return g;
}

class View {
  constructor(box) {
    this.box = box;
    this.canvasBox = box.querySelector(".view-canvas");
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
    this.renderer.setClearColor(0xf3f5f8, 1);
    this.canvasBox.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.01, 200);
    this.camera.up.set(0, 0, 1);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enableDamping = false;
    this.controls.addEventListener("change", () => { this.dirty = true; });
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8090a0, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(3, -4, 6);
    this.scene.add(sun);
    const grid = new THREE.GridHelper(6, 24, 0xc5ccd6, 0xdfe4ea);
    grid.rotation.x = Math.PI / 2;
    grid.position.z = -1.0;
    this.grid = grid;
    this.scene.add(grid);
    this.worldAxes = new THREE.AxesHelper(0.35);
    this.scene.add(this.worldAxes);
    this.robots = [];         // one RobotModel per run
    this.runs = [];
    this.follow = false;
    this.frames = 0;
    this.renders = 0;
    this.dirty = true;
    this.robotVisible = true;
    this.meshCache = {};
    this.pendingMeshes = 0;
    this._lastBase = new THREE.Vector3();
    new ResizeObserver(() => this.resize()).observe(this.canvasBox);
    this.resize();
    const loop = () => { this.frame(); requestAnimationFrame(loop); };
    requestAnimationFrame(loop);
  }

  robotSize(desc) {
    // a length scale for markers: the span of the joint origins (at least 0.5 m)
    let s = 0;
    for (const j of desc.joints) s += Math.hypot(j.xyz[0], j.xyz[1], j.xyz[2]);
    return Math.max(0.5, Math.min(3, s / 2));
  }

  loadMesh(robotIndex, geo, mat, holder) {
    const url = "/api/mesh/" + robotIndex + "/" + geo.mesh;
    this.pendingMeshes++;
    const done = (obj) => {
      holder.add(obj);
      this.pendingMeshes--;
      this.dirty = true;
    };
    const fail = (e) => { console.info("spacearm view: mesh " + url + " not drawn: " + e); this.pendingMeshes--; };
    fetch(url, { credentials: "same-origin" }).then((r) => {
      if (!r.ok) throw new Error("HTTP " + r.status);
      return geo.format === "stl" ? r.arrayBuffer() : r.text();
    }).then(async (data) => {
      if (geo.format === "stl") {
        const { STLLoader } = await import("./vendor/three/addons/STLLoader.js");
        const g = new STLLoader().parse(data);
        g.computeVertexNormals();
        done(new THREE.Mesh(g, mat));
      } else {
        const { ColladaLoader } = await import("./vendor/three/addons/ColladaLoader.js");
        const dae = new ColladaLoader().parse(data, "");
        const obj = dae.scene;
        obj.rotation.set(0, 0, 0);   // URDF meshes are in their link's frame as given
        obj.traverse((o) => { if (o.isMesh && !o.material.map) o.material = mat; });
        done(obj);
      }
    }).catch(fail);
  }

  setScene(payload) {
    for (const r of this.robots) this.scene.remove(r.group);
    this.payload = payload;
    this.runs = payload.runs;
    const overlay = payload.runs.length > 1;
    this.framed = false;
    this.robots = payload.runs.map((run, k) => {
      const m = new RobotModel(payload.robots[run.robot], run.robot, run.color, overlay, this, k);
      this.scene.add(m.group);
      return m;
    });
    this.columns = null;
    this.robots.forEach((m) => m.setPose([0, 0, 0], [1, 0, 0, 0], []));
    this.resetView();
    const legend = this.box.querySelector(".view-legend");
    if (legend) {
      legend.textContent = "";
      if (overlay) {
        payload.runs.forEach((run) => {
          const s = document.createElement("span");
          s.className = "swatch";
          s.style.setProperty("--c", run.color);
          s.textContent = run.label;
          legend.appendChild(s);
        });
      }
    }
    this.dirty = true;
  }

  // ---- data ---------------------------------------------------------------------------------
  indexer(columns) {
    const ix = {};
    columns.forEach((c, i) => { ix[c] = i; });
    const pick = (names) => names.every((n) => n in ix) ? names.map((n) => ix[n]) : null;
    const n = this.robots.length ? this.robots[0].desc.n : 0;
    const qn = [];
    for (let i = 1; i <= n; i++) qn.push("q" + i);
    return {
      base: pick(["base_x", "base_y", "base_z"]), quat: pick(["base_qw", "base_qx", "base_qy", "base_qz"]),
      q: pick(qn), ee: pick(["ee_x", "ee_y", "ee_z"]), eeRef: pick(["ee_ref_x", "ee_ref_y", "ee_ref_z"]),
      att: pick(["base_ref_qw", "base_ref_qx", "base_ref_qy", "base_ref_qz"]), t: ix.t,
    };
  }

  static vals(row, ids) {
    if (!ids) return null;
    const out = ids.map((i) => row[i]);
    return out.every((v) => v !== null && v !== undefined && isFinite(v)) ? out : null;
  }

  applyRow(k, row, ix) {
    const m = this.robots[k];
    const base = View.vals(row, ix.base), quat = View.vals(row, ix.quat), q = View.vals(row, ix.q);
    if (base && quat && q) m.setPose(base, quat, q);
    m.setTargets(View.vals(row, ix.eeRef), View.vals(row, ix.att), View.vals(row, ix.ee));
  }

  addRows(columns, rows) {
    // live: the newest row sets the pose; every row extends the path
    if (!this.robots.length || !rows.length) return;
    if (columns !== this.columns) { this.columns = columns; this.ix = this.indexer(columns); }
    const m = this.robots[0];
    for (const r of rows) {
      const ee = View.vals(r, this.ix.ee), ref = View.vals(r, this.ix.eeRef);
      if (ee) m.pathN = pushPoint(m.pathPos, m.pathN, ee);
      if (ref) m.refN = pushPoint(m.refPos, m.refN, ref);
    }
    m.path.geometry.setDrawRange(0, m.pathN);
    m.path.geometry.attributes.position.needsUpdate = true;
    m.refPath.geometry.setDrawRange(0, m.refN);
    m.refPath.geometry.attributes.position.needsUpdate = true;
    m.refPath.computeLineDistances();
    this.latest = rows[rows.length - 1];
    this.applyRow(0, this.latest, this.ix);
    this.t = this.latest[this.ix.t];
    if (!this.framed) { this.framed = true; this.resetView(); }   // frame the first real pose
    this.dirty = true;
  }

  resetPath() {
    this.framed = false;
    for (const m of this.robots) {
      m.pathN = 0; m.refN = 0;
      m.path.geometry.setDrawRange(0, 0); m.refPath.geometry.setDrawRange(0, 0);
    }
    this.dirty = true;
  }

  loadReplay() {
    // replay: index every run once (paths precomputed; setTime picks the row at t)
    this.replay = this.runs.map((run, k) => {
      const ix = this.indexer(run.columns);
      const m = this.robots[k];
      const rows = run.rows;
      const ts = rows.map((r) => r[ix.t]);
      let n = 0, nr = 0;
      const stride = Math.max(1, Math.ceil(rows.length / PATH_MAX));
      const upto = [];
      for (let i = 0; i < rows.length; i++) {
        if (i % stride === 0) {
          const ee = View.vals(rows[i], ix.ee), ref = View.vals(rows[i], ix.eeRef);
          if (ee) n = pushPoint(m.pathPos, n, ee);
          if (ref) nr = pushPoint(m.refPos, nr, ref);
        }
        upto.push(n);
      }
      m.path.geometry.attributes.position.needsUpdate = true;
      m.refPath.geometry.attributes.position.needsUpdate = true;
      m.refPath.geometry.setDrawRange(0, nr);   // the whole target path, dashed
      m.refPath.computeLineDistances();
      return { ix: ix, ts: ts, upto: upto, rows: rows };
    });
  }

  setTime(t) {
    if (!this.replay) return;
    this.t = t;
    this.replay.forEach((rp, k) => {
      const i = Math.max(0, upperBound(rp.ts, t) - 1);
      this.applyRow(k, rp.rows[i], rp.ix);
      this.robots[k].path.geometry.setDrawRange(0, rp.upto[i]);
    });
    this.dirty = true;
  }

  // ---- camera -------------------------------------------------------------------------------
  bounds() {
    const box = new THREE.Box3();
    for (const m of this.robots) {
      for (const name of Object.keys(m.world)) box.expandByPoint(new THREE.Vector3().setFromMatrixPosition(m.world[name]));
      if (m.ee.visible) box.expandByPoint(m.ee.position);
      if (m.target.visible) box.expandByPoint(m.target.position);
      m.body.updateMatrixWorld(true);
      box.expandByObject(m.body);
    }
    if (box.isEmpty()) box.set(new THREE.Vector3(-1, -1, -1), new THREE.Vector3(1, 1, 1));
    return box;
  }

  resetView() {
    for (const m of this.robots) m.body.updateMatrixWorld(true);
    const box = this.bounds();
    const c = box.getCenter(new THREE.Vector3());
    const r = Math.max(0.5, box.getSize(new THREE.Vector3()).length() / 2);
    const dist = r / Math.sin((this.camera.fov * Math.PI / 180) / 2) * 0.95;
    const dir = new THREE.Vector3(1.0, -1.35, 0.75).normalize();
    this.camera.position.copy(c).addScaledVector(dir, dist);
    this.camera.near = dist / 100; this.camera.far = dist * 20;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(c);
    this.controls.update();
    this.grid.position.set(c.x, c.y, box.min.z - 0.05 * r);
    if (this.robots.length) this._lastBase.copy(this.robots[0].basePos);
    this.dirty = true;
  }

  setFollow(on) {
    this.follow = !!on;
    if (this.robots.length) this._lastBase.copy(this.robots[0].basePos);
  }

  resize() {
    const w = Math.max(200, this.canvasBox.clientWidth), h = Math.max(200, this.canvasBox.clientHeight);
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = w + "px";
    this.renderer.domElement.style.height = h + "px";
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  frame() {
    this.frames++;
    if (this.follow && this.robots.length) {
      const b = this.robots[0].basePos;
      const d = b.clone().sub(this._lastBase);
      if (d.lengthSq() > 0) {
        this.camera.position.add(d);
        this.controls.target.add(d);
        this.controls.update();
        this._lastBase.copy(b);
        this.dirty = true;
      }
    }
    if (!this.dirty) return;
    this.dirty = false;
    this.renderer.render(this.scene, this.camera);
    this.renders++;
    const el = this.box;
    el.dataset.renders = String(this.renders);
    if (typeof this.t === "number") el.dataset.t = this.t.toFixed(3);
  }

  // ---- for tests and tools ------------------------------------------------------------------
  project(points) {
    // world points (m) -> CSS pixels in the canvas, with the camera as last rendered
    const w = this.renderer.domElement.clientWidth, h = this.renderer.domElement.clientHeight;
    return points.map((p) => {
      const v = new THREE.Vector3(p[0], p[1], p[2]).project(this.camera);
      return [(v.x + 1) / 2 * w, (1 - v.y) / 2 * h, v.z];
    });
  }

  setMarkersVisible(on) {
    // the end-effector, target, path and CoM markers (they are drawn over the bodies)
    for (const m of this.robots) {
      for (const o of [m.ee, m.target, m.com, m.path, m.refPath, m.ghost, m.baseAxes]) o.visible = !!on;
    }
    this.dirty = true;
  }

  setRobotVisible(on) {
    this.robotVisible = !!on;
    for (const m of this.robots) { m.body.visible = on; m.sticks.visible = on; m.balls.forEach((b) => { b.visible = on; }); }
    this.dirty = true;
  }
}

function pushPoint(buf, n, p) {
  if (n >= PATH_MAX) {     // keep every other point and go on
    for (let i = 0; i < PATH_MAX / 2; i++) buf.copyWithin(3 * i, 6 * i, 6 * i + 3);
    n = PATH_MAX / 2;
  }
  buf[3 * n] = p[0]; buf[3 * n + 1] = p[1]; buf[3 * n + 2] = p[2];
  return n + 1;
}

function upperBound(a, x) {
  let lo = 0, hi = a.length;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (a[mid] <= x) lo = mid + 1; else hi = mid; }
  return lo;
}

function init() {
  const box = document.getElementById("view");
  if (!box) return;
  let view = null;   // made on the first scene with a robot (no WebGL context otherwise)
  const make = () => {
    try {
      view = new View(box);
    } catch (e) {
      box.querySelector(".view-canvas").textContent = "3D view unavailable: " + e.message;
      console.warn("spacearm view: " + e);
      return null;
    }
    box.querySelector("#view-reset").addEventListener("click", () => view.resetView());
    const follow = box.querySelector("#view-follow");
    follow.addEventListener("change", () => view.setFollow(follow.checked));
    api.view = view;
    return view;
  };
  const api = {
    view: null,
    THREE: THREE,
    setScene: (p) => {
      if (!p.robots.length) { document.body.classList.add("no-view"); return; }
      if (view || make()) view.setScene(p);
    },
    addRows: (cols, rows) => { if (view) view.addRows(cols, rows); },
    resetPath: () => { if (view) view.resetPath(); },
    loadReplay: () => { if (view) view.loadReplay(); },
    setTime: (t) => { if (view) view.setTime(t); },
    resetView: () => { if (view) view.resetView(); },
    project: (pts) => view.project(pts),
    linkOrigins: (k) => view.robots[k || 0].linkOrigins(),
    comPosition: (k) => view.robots[k || 0].com.position.toArray(),
    setRobotVisible: (on) => view.setRobotVisible(on),
    setMarkersVisible: (on) => view.setMarkersVisible(on),
    renderNow: () => { view.dirty = true; view.frame(); return view.renders; },
    info: () => (view ? { frames: view.frames, renders: view.renders, t: view.t,
                          runs: view.robots.length, pendingMeshes: view.pendingMeshes } : {}),
  };
  window.spacearmView = api;
}

init();
