// shipcad report viewer: the mesh of report.html in plain WebGL, and the links from the
// page's tables to the view. No library, no network: the arrays are in the page
// (zlib + base64, opened with the browser's own DecompressionStream).
(function () {
  "use strict";
  const DATA = JSON.parse(document.getElementById("shipcad-data").textContent);
  const M = DATA.mesh;
  const api = { ready: false, draws: 0, error: null };
  window.shipcad = api;
  const status = document.getElementById("view-status");

  // ------------------------------------------------------------------ arrays
  async function unpack(b64, Type) {
    const text = atob(b64);
    const bytes = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Type(await new Response(stream).arrayBuffer());
  }
  function runningSum(a) {
    for (let i = 1; i < a.length; i++) a[i] += a[i - 1];
    return a;
  }
  async function loadMesh() {
    const keys = ["eta", "aspect_ratio", "min_angle_deg", "max_angle_deg", "warp_deg"];
    const [nodes, shells, group, beams, beamGroup, outline, violations, ...measures] = await Promise.all([
      unpack(M.nodes, Int32Array), unpack(M.shells, Int32Array), unpack(M.shell_group, Int32Array),
      unpack(M.beams, Int32Array), unpack(M.beam_group, Int32Array), unpack(M.outline, Int32Array),
      unpack(M.violations, Uint8Array), ...keys.map((k) => unpack(M[k], Uint16Array))]);
    const n = M.n_nodes, xyz = new Float64Array(3 * n);
    for (let axis = 0; axis < 3; axis++) {
      let v = 0;
      for (let i = 0; i < n; i++) { v += nodes[axis * n + i]; xyz[3 * i + axis] = M.origin[axis] + v * M.step; }
    }
    const mesh = { n: n, xyz: xyz, nq: M.n_quads, nt: M.n_trias, shells: runningSum(shells), group: group,
      beams: runningSum(beams), beamGroup: beamGroup, outline: runningSum(outline), violations: violations };
    keys.forEach((k, i) => { mesh[k] = measures[i]; });
    mesh.ne = mesh.nq + mesh.nt;
    return mesh;
  }
  function measure(mesh, key, e) {
    const v = mesh[key][e];
    return v === M.missing ? null : v / M.scales[key];
  }
  function elementNodes(mesh, e) {
    if (e < mesh.nq) return Array.from(mesh.shells.subarray(4 * e, 4 * e + 4));
    const s = 4 * mesh.nq + 3 * (e - mesh.nq);
    return Array.from(mesh.shells.subarray(s, s + 3));
  }

  // ------------------------------------------------------------------ colours
  const RAMP = [[49, 54, 149], [69, 117, 180], [116, 173, 209], [171, 217, 233], [254, 224, 144],
    [253, 174, 97], [244, 109, 67], [215, 48, 39]];
  function ramp(t) { // 0 good (blue) .. 1 bad (red)
    t = Math.min(Math.max(t, 0), 1) * (RAMP.length - 1);
    const i = Math.min(Math.floor(t), RAMP.length - 2), f = t - i;
    return RAMP[i].map((c, k) => Math.round(c + f * (RAMP[i + 1][k] - c)));
  }
  function hashColour(k) {
    const h = (k * 0.618033988749895) % 1, s = 0.55, l = 0.6;
    const f = (n) => { const a = s * Math.min(l, 1 - l), q = (n + h * 12) % 12;
      return Math.round(255 * (l - a * Math.max(-1, Math.min(q - 3, 9 - q, 1)))); };
    return [f(0), f(8), f(4)];
  }
  const GREY = [200, 200, 200], MISSING_COLOUR = [150, 150, 150];
  const ROLE_COLOURS = { web_strip: [214, 96, 77], flange: [244, 165, 130], regular: [146, 197, 222],
    warped: [153, 112, 171] };
  const BIT_COLOURS = { 1: [215, 48, 39], 2: [253, 174, 97], 4: [254, 224, 144], 8: [153, 112, 171],
    16: [90, 0, 0], 32: [160, 0, 120], 64: [120, 60, 0], 128: [0, 120, 120] };

  function colourMode(mesh, mode) {
    // -> {colour(e) -> [r,g,b], legend: [[colour, text]]}
    const groups = DATA.groups;
    if (mode === "source") return { colour: (e) => hashColour(mesh.group[e]), legend: [["", "each plate its colour"]] };
    if (mode === "kind") {
      const colour = (e) => ROLE_COLOURS[(groups[mesh.group[e]].role || "").split("+")[0]] || GREY;
      return { colour: colour, legend: Object.entries(ROLE_COLOURS).map(([k, c]) => [c, k]) };
    }
    if (mode === "thickness" || mode === "material") {
      const key = mode === "thickness" ? (g) => g.thickness : (g) => g.material;
      const values = Array.from(new Set(groups.filter((g) => g.kind === "plate").map(key))).sort((a, b) => a - b);
      const index = new Map(values.map((v, i) => [v, i]));
      const colourOf = (v) => ramp(values.length > 1 ? index.get(v) / (values.length - 1) : 0);
      const label = mode === "thickness" ? (v) => v + " mm" : (v) => DATA.materials[v] || String(v);
      return { colour: (e) => colourOf(key(groups[mesh.group[e]])), legend: values.slice(0, 24).map((v) => [colourOf(v), label(v)]) };
    }
    if (mode === "eta") {
      return { colour: (e) => { const v = measure(mesh, "eta", e); return v === null ? MISSING_COLOUR : ramp(1 - v); },
        legend: [[ramp(0), "1.0"], [ramp(0.5), "0.5 (an angle at 45/135)"], [ramp(1), "0"], [MISSING_COLOUR, "triangle"]] };
    }
    if (mode === "aspect") {
      return { colour: (e) => { const v = measure(mesh, "aspect_ratio", e); return ramp(v === null ? 1 : (v - 1) / 4); },
        legend: [[ramp(0), "1"], [ramp(0.5), "3 (quad limit)"], [ramp(1), "5 and above"]] };
    }
    if (mode === "deviation") {
      const dev = (e) => { const lo = measure(mesh, "min_angle_deg", e), hi = measure(mesh, "max_angle_deg", e);
        const ideal = e < mesh.nq ? 90 : 60; return Math.max(ideal - lo, hi - ideal); };
      return { colour: (e) => ramp(dev(e) / 45),
        legend: [[ramp(0), "0 deg"], [ramp(0.5), "22.5 deg"], [ramp(1), "45 deg and more (quad rule)"]] };
    }
    const colour = (e) => { const b = mesh.violations[e]; if (!b) return [225, 225, 225];
      for (let bit = 1; bit <= 128; bit <<= 1) if (b & bit) return BIT_COLOURS[bit]; return GREY; };
    return { colour: colour, legend: [[[225, 225, 225], "no rule broken"]].concat(
      DATA.rules.map((r) => [BIT_COLOURS[r.bit], r.key])) };
  }

  // ------------------------------------------------------------------ matrices
  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0];
  }
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const unit = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
  function lookAt(eye, target, up) {
    const z = unit(sub(eye, target)), x = unit(cross(up, z)), y = cross(z, x);
    return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, eye), -dot(y, eye), -dot(z, eye), 1];
  }
  function multiply(a, b) {
    const out = new Array(16).fill(0);
    for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) for (let k = 0; k < 4; k++) out[4 * c + r] += a[4 * k + r] * b[4 * c + k];
    return out;
  }

  // ------------------------------------------------------------------ GL
  const VS_MESH = "attribute vec3 aPos; attribute vec3 aNrm; attribute vec3 aCol; uniform mat4 uMvp; uniform vec3 uLight;" +
    "varying vec3 vCol; void main() { gl_Position = uMvp * vec4(aPos, 1.0);" +
    "float l = abs(dot(normalize(aNrm), uLight)); vCol = aCol * (0.45 + 0.55 * l); }";
  const FS_COLOUR = "precision mediump float; uniform float uAlpha; varying vec3 vCol;" +
    "void main() { gl_FragColor = vec4(vCol, uAlpha); }";
  const VS_PICK = "attribute vec3 aPos; attribute vec3 aCol; uniform mat4 uMvp; varying vec3 vCol;" +
    "void main() { gl_Position = uMvp * vec4(aPos, 1.0); vCol = aCol; }";
  const VS_LINE = "attribute vec3 aPos; uniform mat4 uMvp; void main() { gl_Position = uMvp * vec4(aPos, 1.0); }";
  const FS_LINE = "precision mediump float; uniform vec3 uColour; void main() { gl_FragColor = vec4(uColour, 1.0); }";
  const VS_POINT = "attribute vec3 aPos; attribute vec3 aCol; uniform mat4 uMvp; uniform float uSize; varying vec3 vCol;" +
    "void main() { gl_Position = uMvp * vec4(aPos, 1.0); gl_PointSize = uSize; vCol = aCol; }";
  const FS_POINT = "precision mediump float; varying vec3 vCol; void main() {" +
    "vec2 d = gl_PointCoord - vec2(0.5); float r = dot(d, d); if (r > 0.25) discard;" +
    "gl_FragColor = vec4(r > 0.12 ? vec3(0.0) : vCol, 1.0); }";

  function program(gl, vs, fs) {
    const p = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(p, s);
    }
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    const loc = (n) => gl.getUniformLocation(p, n);
    return { p: p, attr: (n) => gl.getAttribLocation(p, n), uni: loc };
  }
  function buffer(gl, data) {
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }
  function bindAttr(gl, prog, name, buf, size, type, normalized) {
    const a = prog.attr(name);
    if (a < 0) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(a);
    gl.vertexAttribPointer(a, size, type, normalized, 0, 0);
  }

  function start(mesh) {
    const canvas = document.getElementById("view");
    canvas.width = Math.max(480, Math.min(window.innerWidth - 60, 1280));
    const gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true });
    if (!gl) throw new Error("WebGL is not available in this browser: the tables below still work");
    // bounding box and a centre the Float32 coordinates are relative to
    const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < mesh.n; i++) for (let k = 0; k < 3; k++) {
      const v = mesh.xyz[3 * i + k]; if (v < lo[k]) lo[k] = v; if (v > hi[k]) hi[k] = v;
    }
    if (!mesh.n) { lo.fill(0); hi.fill(1); }
    const centre = [0, 1, 2].map((k) => (lo[k] + hi[k]) / 2);
    const radius = Math.max(Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2, 1);
    const P = (i) => [mesh.xyz[3 * i] - centre[0], mesh.xyz[3 * i + 1] - centre[1], mesh.xyz[3 * i + 2] - centre[2]];

    const nTri = 2 * mesh.nq + mesh.nt;
    const pos = new Float32Array(9 * nTri), nrm = new Float32Array(9 * nTri);
    const col = new Uint8Array(9 * nTri), pid = new Uint8Array(9 * nTri);
    const firstVertex = (e) => (e < mesh.nq ? 6 * e : 6 * mesh.nq + 3 * (e - mesh.nq));
    for (let e = 0; e < mesh.ne; e++) {
      const nodes = elementNodes(mesh, e), p = nodes.map(P);
      const tris = nodes.length === 4 ? [[0, 1, 2], [0, 2, 3]] : [[0, 1, 2]];
      const n = nodes.length === 4 ? unit(cross(sub(p[2], p[0]), sub(p[3], p[1]))) : unit(cross(sub(p[1], p[0]), sub(p[2], p[0])));
      const id = e + 1, idc = [(id >> 16) & 255, (id >> 8) & 255, id & 255];
      let v = firstVertex(e);
      for (const t of tris) for (const c of t) {
        pos.set(p[c], 3 * v); nrm.set(n, 3 * v); pid.set(idc, 3 * v); v++;
      }
    }
    function linePositions(pairs) {
      const out = new Float32Array(pairs.length * 3);
      for (let i = 0; i < pairs.length; i++) out.set(P(pairs[i]), 3 * i);
      return out;
    }
    function allEdges() {
      const pairs = new Int32Array(2 * (4 * mesh.nq + 3 * mesh.nt));
      let k = 0;
      for (let e = 0; e < mesh.ne; e++) {
        const nodes = elementNodes(mesh, e);
        for (let c = 0; c < nodes.length; c++) { pairs[k++] = nodes[c]; pairs[k++] = nodes[(c + 1) % nodes.length]; }
      }
      return linePositions(pairs);
    }
    const progMesh = program(gl, VS_MESH, FS_COLOUR), progPick = program(gl, VS_PICK, FS_COLOUR);
    const progLine = program(gl, VS_LINE, FS_LINE), progPoint = program(gl, VS_POINT, FS_POINT);
    const bufPos = buffer(gl, pos), bufNrm = buffer(gl, nrm), bufCol = buffer(gl, col), bufPid = buffer(gl, pid);
    const bufOutline = buffer(gl, linePositions(mesh.outline)), bufBeams = buffer(gl, linePositions(mesh.beams));
    let bufEdges = null, nEdgeVerts = 0;

    // markers: response points (blue), repair items (orange), the picked element (magenta)
    const markers = [];
    DATA.points.forEach((pt) => markers.push({ xyz: pt.xyz, colour: [40, 90, 220], what: "response point " + pt.id }));
    const repairStart = markers.length;
    DATA.repair.forEach((item) => { if (item.xyz) markers.push({ xyz: item.xyz, colour: [255, 140, 0], what: item.text, repair: true }); });
    const markerOfItem = {};
    { let k = repairStart; DATA.repair.forEach((item, i) => { if (item.xyz) markerOfItem[i] = k++; }); }
    const markerOfProblem = {};
    DATA.problems.forEach((item, i) => { markerOfProblem[i] = markers.length; markers.push({ xyz: item.xyz, colour: [230, 0, 0], what: item.text }); });
    let selectedMarker = null, pickedPoint = null;

    // ------------------------------------------------------------ state
    const cam = { target: [0, 0, 0], dist: 2.0 * radius, yaw: -0.9, pitch: 0.55 };
    let mode = "source", selectedGroups = null, selectedElement = null, needsDraw = true;
    const modeSelect = document.getElementById("colour-by"), legend = document.getElementById("legend");
    const info = document.getElementById("info");
    const edgesBox = document.getElementById("show-edges"), markersBox = document.getElementById("show-markers");
    edgesBox.checked = !!DATA.edges_by_default;

    function recolour() {
      const m = colourMode(mesh, mode);
      for (let e = 0; e < mesh.ne; e++) {
        let c = m.colour(e);
        if (e === selectedElement) c = [255, 0, 255];
        const v0 = firstVertex(e), nv = e < mesh.nq ? 6 : 3;
        for (let v = v0; v < v0 + nv; v++) { col[3 * v] = c[0]; col[3 * v + 1] = c[1]; col[3 * v + 2] = c[2]; }
      }
      gl.bindBuffer(gl.ARRAY_BUFFER, bufCol); gl.bufferData(gl.ARRAY_BUFFER, col, gl.DYNAMIC_DRAW);
      buildSelection();
      legend.innerHTML = "";
      for (const [c, text] of m.legend) {
        const row = document.createElement("div");
        if (c) { const s = document.createElement("span"); s.className = "swatch"; s.style.background = "rgb(" + c.join(",") + ")"; row.appendChild(s); }
        row.appendChild(document.createTextNode(text));
        legend.appendChild(row);
      }
      needsDraw = true;
    }

    function matrices() {
      const cp = Math.cos(cam.pitch), dir = [cp * Math.cos(cam.yaw), cp * Math.sin(cam.yaw), Math.sin(cam.pitch)];
      const eye = cam.target.map((t, k) => t + cam.dist * dir[k]);
      const view = lookAt(eye, cam.target, [0, 0, 1]);
      const near = Math.max(cam.dist * 0.02, 0.01), far = cam.dist + 3 * radius;
      const proj = perspective(Math.PI / 4, canvas.width / canvas.height, near, far);
      return { mvp: multiply(proj, view), light: dir, right: [view[0], view[4], view[8]], up: [view[1], view[5], view[9]] };
    }

    // a shown plate: the model is drawn as a faint ghost, the plate on top of it with its edges
    let selection = null;
    function buildSelection() {
      if (selection) { for (const b of selection.buffers) gl.deleteBuffer(b); selection = null; }
      if (!selectedGroups) return;
      const members = [];
      let nv = 0, ne = 0;
      for (let e = 0; e < mesh.ne; e++) if (selectedGroups.has(mesh.group[e])) { members.push(e); nv += e < mesh.nq ? 6 : 3; ne += e < mesh.nq ? 8 : 6; }
      const sp = new Float32Array(3 * nv), sn = new Float32Array(3 * nv), sc = new Uint8Array(3 * nv), si = new Uint8Array(3 * nv);
      const se = new Float32Array(3 * ne);
      let v = 0, k = 0;
      for (const e of members) {
        const v0 = firstVertex(e), n = e < mesh.nq ? 6 : 3;
        sp.set(pos.subarray(3 * v0, 3 * (v0 + n)), 3 * v); sn.set(nrm.subarray(3 * v0, 3 * (v0 + n)), 3 * v);
        sc.set(col.subarray(3 * v0, 3 * (v0 + n)), 3 * v); si.set(pid.subarray(3 * v0, 3 * (v0 + n)), 3 * v);
        v += n;
        const nodes = elementNodes(mesh, e);
        for (let c = 0; c < nodes.length; c++) { se.set(P(nodes[c]), 3 * k++); se.set(P(nodes[(c + 1) % nodes.length]), 3 * k++); }
      }
      const buffers = [buffer(gl, sp), buffer(gl, sn), buffer(gl, sc), buffer(gl, si), buffer(gl, se)];
      selection = { buffers: buffers, pos: buffers[0], nrm: buffers[1], col: buffers[2], pid: buffers[3], edges: buffers[4],
        vertices: nv, edgeVertices: ne };
    }

    function drawTriangles(m, set, pick, alpha) {
      const prog = pick ? progPick : progMesh;
      gl.useProgram(prog.p);
      gl.uniformMatrix4fv(prog.uni("uMvp"), false, m.mvp);
      gl.uniform1f(prog.uni("uAlpha"), alpha);
      if (!pick) gl.uniform3fv(prog.uni("uLight"), m.light);
      bindAttr(gl, prog, "aPos", set.pos, 3, gl.FLOAT, false);
      if (!pick) bindAttr(gl, prog, "aNrm", set.nrm, 3, gl.FLOAT, false);
      bindAttr(gl, prog, "aCol", pick ? set.pid : set.col, 3, gl.UNSIGNED_BYTE, true);
      gl.drawArrays(gl.TRIANGLES, 0, set.vertices);
      for (let a = 0; a < 4; a++) gl.disableVertexAttribArray(a);
    }
    function drawLines(m, lines) {
      gl.useProgram(progLine.p);
      gl.uniformMatrix4fv(progLine.uni("uMvp"), false, m.mvp);
      for (const [buf, count, colour] of lines) {
        if (!count) continue;
        gl.uniform3fv(progLine.uni("uColour"), colour);
        bindAttr(gl, progLine, "aPos", buf, 3, gl.FLOAT, false);
        gl.drawArrays(gl.LINES, 0, count);
      }
      for (let a = 0; a < 4; a++) gl.disableVertexAttribArray(a);
    }
    const whole = { pos: bufPos, nrm: bufNrm, col: bufCol, pid: bufPid, vertices: 3 * nTri };

    function drawScene(pick, pickSet) {
      const m = matrices();
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(pick ? 0 : 1, pick ? 0 : 1, pick ? 0 : 1, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.enable(gl.DEPTH_TEST); gl.depthFunc(gl.LEQUAL);
      gl.enable(gl.POLYGON_OFFSET_FILL); gl.polygonOffset(1, 1);
      if (pick) { drawTriangles(m, pickSet, true, 1); return; }
      const beams = [bufBeams, mesh.beams.length, [0.7, 0.05, 0.05]];
      if (selection) {
        gl.enable(gl.BLEND); gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA); gl.depthMask(false);
        drawTriangles(m, whole, false, 0.12);
        gl.disable(gl.BLEND); gl.depthMask(true);
        drawLines(m, [[bufOutline, mesh.outline.length, [0.78, 0.78, 0.78]], beams]);
        gl.clear(gl.DEPTH_BUFFER_BIT);
        drawTriangles(m, selection, false, 1);
        gl.disable(gl.POLYGON_OFFSET_FILL);
        drawLines(m, [[selection.edges, selection.edgeVertices, [0.2, 0.2, 0.2]]]);
      } else {
        drawTriangles(m, whole, false, 1);
        gl.disable(gl.POLYGON_OFFSET_FILL);
        const lines = [[bufOutline, mesh.outline.length, [0.15, 0.15, 0.15]], beams];
        if (edgesBox.checked) {
          if (!bufEdges) { const e = allEdges(); nEdgeVerts = e.length / 3; bufEdges = buffer(gl, e); }
          lines.unshift([bufEdges, nEdgeVerts, [0.35, 0.35, 0.35]]);
        }
        drawLines(m, lines);
      }
      const shown = markers.filter((mk, k) => !mk.repair || markersBox.checked || k === selectedMarker);
      if (pickedPoint) shown.push({ xyz: pickedPoint, colour: [255, 0, 255] });
      if (shown.length) {
        const mp = new Float32Array(3 * shown.length), mc = new Uint8Array(3 * shown.length);
        shown.forEach((mk, k) => { mp.set(sub(mk.xyz, centre), 3 * k); mc.set(mk.colour, 3 * k); });
        gl.disable(gl.DEPTH_TEST);
        gl.useProgram(progPoint.p);
        gl.uniformMatrix4fv(progPoint.uni("uMvp"), false, m.mvp);
        gl.uniform1f(progPoint.uni("uSize"), 11);
        const b1 = buffer(gl, mp), b2 = buffer(gl, mc);
        bindAttr(gl, progPoint, "aPos", b1, 3, gl.FLOAT, false);
        bindAttr(gl, progPoint, "aCol", b2, 3, gl.UNSIGNED_BYTE, true);
        gl.drawArrays(gl.POINTS, 0, shown.length);
        gl.deleteBuffer(b1); gl.deleteBuffer(b2);
      }
      for (let a = 0; a < 4; a++) gl.disableVertexAttribArray(a);
      api.draws++;
    }

    let pickFb = null;
    function pickAt(x, y) {
      if (!pickFb) {
        pickFb = gl.createFramebuffer();
        const db = gl.createRenderbuffer();
        gl.bindRenderbuffer(gl.RENDERBUFFER, db); gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT16, canvas.width, canvas.height);
        pickFb.tex = gl.createTexture();
        gl.bindTexture(gl.TEXTURE_2D, pickFb.tex);
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, canvas.width, canvas.height, 0, gl.RGBA, gl.UNSIGNED_BYTE, null);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
        gl.bindFramebuffer(gl.FRAMEBUFFER, pickFb);
        gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, pickFb.tex, 0);
        gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, db);
      }
      gl.bindFramebuffer(gl.FRAMEBUFFER, pickFb);
      gl.disable(gl.DITHER);
      let id = 0;
      gl.enable(gl.SCISSOR_TEST);  // only the pixel under the pointer is drawn
      gl.scissor(Math.round(x), Math.round(canvas.height - y), 1, 1);
      for (const set of selection ? [selection, whole] : [whole]) {  // the shown plate first: it is drawn on top
        drawScene(true, set);
        const px = new Uint8Array(4);
        gl.readPixels(Math.round(x), Math.round(canvas.height - y), 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
        id = (px[0] << 16) | (px[1] << 8) | px[2];
        if (id) break;
      }
      gl.disable(gl.SCISSOR_TEST);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.enable(gl.DITHER);
      needsDraw = true;
      return id > 0 && id <= mesh.ne ? id - 1 : null;
    }

    function describe(e) {
      const g = DATA.groups[mesh.group[e]], bits = mesh.violations[e];
      const f = (v, d) => (v === null ? "-" : v.toFixed(d));
      const rules = DATA.rules.filter((r) => bits & r.bit).map((r) => "  " + r.text);
      return "element " + (e + 1) + " (" + (e < mesh.nq ? "quad" : "triangle") + ")\n" +
        "plate " + g.id + " (" + g.role + "), t = " + g.thickness + " mm, " + DATA.materials[g.material] + "\n" +
        "eta " + f(measure(mesh, "eta", e), 4) + ", aspect ratio " + f(measure(mesh, "aspect_ratio", e), 2) + "\n" +
        "angles " + f(measure(mesh, "min_angle_deg", e), 2) + " - " + f(measure(mesh, "max_angle_deg", e), 2) +
        " deg, warp " + f(measure(mesh, "warp_deg", e), 2) + " deg\n" +
        (rules.length ? "rules broken:\n" + rules.join("\n") : "no rule broken");
    }
    function centroid(e) {
      const p = elementNodes(mesh, e).map(P);
      return [0, 1, 2].map((k) => p.reduce((s, q) => s + q[k], 0) / p.length);
    }
    function selectElement(e, move) {
      selectedElement = e; selectedMarker = null;
      pickedPoint = null;
      if (e === null) { info.textContent = "click an element"; recolour(); return; }
      info.textContent = describe(e);
      markRow(DATA.groups[mesh.group[e]].id);
      if (move) {  // its plate on top of the ghost (a web element under a deck stays visible), seen face on
        const nodes = elementNodes(mesh, e).map(P), c = centroid(e);
        const size = Math.max(...nodes.map((q) => Math.hypot(q[0] - c[0], q[1] - c[1], q[2] - c[2])));
        selectedGroups = new Set([mesh.group[e]]);
        const v = 3 * firstVertex(e);
        faceCamera([nrm[v], nrm[v + 1], nrm[v + 2]]);
        cam.target = c; cam.dist = Math.max(size * 15, radius * 0.01);
        pickedPoint = c.map((v, k) => v + centre[k]);
      }
      recolour();
    }
    function faceCamera(normal) {
      // turn the view most of the way to look along `normal`, from the side it is seen from now
      if (Math.hypot(normal[0], normal[1], normal[2]) < 1e-12) return;
      const cp = Math.cos(cam.pitch), now = [cp * Math.cos(cam.yaw), cp * Math.sin(cam.yaw), Math.sin(cam.pitch)];
      let n = unit(normal);
      if (dot(n, now) < 0) n = n.map((x) => -x);
      const d = unit(n.map((x, k) => 0.75 * x + 0.25 * now[k]));
      cam.pitch = Math.max(-1.55, Math.min(1.55, Math.asin(d[2])));
      if (Math.hypot(d[0], d[1]) > 1e-6) cam.yaw = Math.atan2(d[1], d[0]);
    }
    function showGroups(groupSet, label) {
      selectedGroups = groupSet && groupSet.size ? groupSet : null;
      selectedElement = null; pickedPoint = null;
      if (selectedGroups) {
        const a = [Infinity, Infinity, Infinity], b = [-Infinity, -Infinity, -Infinity], normal = [0, 0, 0];
        for (let e = 0; e < mesh.ne; e++) {
          if (!selectedGroups.has(mesh.group[e])) continue;
          for (const i of elementNodes(mesh, e)) { const q = P(i); for (let k = 0; k < 3; k++) { a[k] = Math.min(a[k], q[k]); b[k] = Math.max(b[k], q[k]); } }
          const v = 3 * firstVertex(e);
          for (let k = 0; k < 3; k++) normal[k] += nrm[v + k];
        }
        if (a[0] <= b[0]) {
          faceCamera(normal);
          cam.target = [0, 1, 2].map((k) => (a[k] + b[k]) / 2);
          cam.dist = Math.max(1.25 * Math.hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]), radius * 0.02);
        }
        info.textContent = label;
      }
      recolour();
    }
    function showMarker(k) {
      if (k === undefined) return;
      selectedMarker = k; selectedElement = null; selectedGroups = null; pickedPoint = markers[k].xyz;
      cam.target = sub(markers[k].xyz, centre); cam.dist = radius * 0.3;
      info.textContent = markers[k].what;
      recolour();
    }
    function resetView() {
      cam.target = [0, 0, 0]; cam.dist = 2.0 * radius; selectedGroups = null; selectedElement = null;
      selectedMarker = null; pickedPoint = null; info.textContent = "click an element"; recolour();
    }

    // ------------------------------------------------------------ mouse
    let drag = null;
    canvas.addEventListener("contextmenu", (ev) => ev.preventDefault());
    canvas.addEventListener("mousedown", (ev) => { drag = { x: ev.clientX, y: ev.clientY, moved: false, pan: ev.button === 2 || ev.shiftKey }; });
    window.addEventListener("mouseup", (ev) => {
      if (drag && !drag.moved && ev.target === canvas && ev.button === 0) {
        const r = canvas.getBoundingClientRect();
        const e = pickAt((ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height);
        selectElement(e, false);
      }
      drag = null;
    });
    window.addEventListener("mousemove", (ev) => {
      if (!drag) return;
      const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
      if (!drag.moved) return;
      drag.x = ev.clientX; drag.y = ev.clientY;
      if (drag.pan) {
        const m = matrices(), s = cam.dist / canvas.height;
        cam.target = cam.target.map((t, k) => t - (dx * m.right[k] - dy * m.up[k]) * s);
      } else {
        cam.yaw -= dx * 0.008; cam.pitch = Math.min(1.55, Math.max(-1.55, cam.pitch + dy * 0.008));
      }
      needsDraw = true;
    });
    canvas.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      cam.dist = Math.min(Math.max(cam.dist * Math.exp(ev.deltaY * 0.001), radius * 0.001), radius * 20);
      needsDraw = true;
    }, { passive: false });
    modeSelect.addEventListener("change", () => { mode = modeSelect.value; recolour(); });
    edgesBox.addEventListener("change", () => { needsDraw = true; });
    markersBox.addEventListener("change", () => { needsDraw = true; });
    document.getElementById("reset-view").addEventListener("click", resetView);

    // ------------------------------------------------------------ the page's tables
    const rowsByPlate = new Map();
    document.querySelectorAll("table.plates tbody tr").forEach((tr) => {
      rowsByPlate.set(Number(tr.dataset.plate), tr);
      tr.addEventListener("click", () => {
        const groups = new Set(tr.dataset.groups.split(" ").filter((s) => s).map(Number));
        markRow(Number(tr.dataset.plate));
        showGroups(groups, "plate " + tr.dataset.plate + ": " + tr.cells[3].textContent + " elements, eta_bar " +
          tr.cells[6].textContent + ", " + tr.cells[8].textContent + " elements breaking a rule");
      });
    });
    function markRow(plate) {
      document.querySelectorAll("table.plates tr.selected").forEach((r) => r.classList.remove("selected"));
      const tr = rowsByPlate.get(plate);
      if (tr) tr.classList.add("selected");
    }
    document.querySelectorAll("button.show-element").forEach((b) => b.addEventListener("click", () => {
      selectedGroups = null; selectElement(Number(b.dataset.element), true);
    }));
    document.querySelectorAll("button.show-marker").forEach((b) => b.addEventListener("click", () => {
      showMarker(markerOfItem[Number(b.dataset.marker)]);
    }));
    document.querySelectorAll("button.show-problem").forEach((b) => b.addEventListener("click", () => {
      showMarker(markerOfProblem[Number(b.dataset.problem)]);
    }));

    api.showPlate = (plate) => { const tr = rowsByPlate.get(plate); if (tr) tr.click(); };
    api.showElement = (e) => selectElement(e, true);
    api.pickAt = pickAt;
    api.camera = () => JSON.parse(JSON.stringify(cam));
    api.selected = () => ({ element: selectedElement, groups: selectedGroups ? Array.from(selectedGroups) : null });

    recolour();
    function frame() {
      if (needsDraw) { needsDraw = false; drawScene(false); if (!api.ready) { api.ready = true; document.body.dataset.viewReady = "1"; } }
      requestAnimationFrame(frame);
    }
    requestAnimationFrame(frame);
    status.textContent = mesh.ne.toLocaleString("en") + " shell elements, " + (mesh.beams.length / 2).toLocaleString("en") +
      " beams, " + DATA.points.length + " response points" + (DATA.edges_by_default ? "" : "; element edges off for a model this large (tick to draw them)");
  }

  // ------------------------------------------------------------------ tables without the view
  function setUpPlateTable() {
    const table = document.querySelector("table.plates");
    if (!table) return;
    const body = table.tBodies[0], heads = Array.from(table.tHead.rows[0].cells);
    const rows = Array.from(body.rows), keys = rows.map((r) => JSON.parse(r.dataset.keys));
    rows.forEach((r, i) => { r._keys = keys[i]; });
    let sortedBy = null, up = true;
    heads.forEach((th, col) => th.addEventListener("click", () => {
      up = sortedBy === col ? !up : true; sortedBy = col;
      heads.forEach((h) => h.classList.remove("sorted-up", "sorted-down"));
      th.classList.add(up ? "sorted-up" : "sorted-down");
      const sorted = rows.slice().sort((a, b) => {
        const x = a._keys[col], y = b._keys[col];
        if (x === null || y === null) return (x === null) - (y === null);
        const c = typeof x === "number" ? x - y : String(x).localeCompare(String(y));
        return up ? c : -c;
      });
      sorted.forEach((r) => body.appendChild(r));
    }));
    const names = heads.map((h) => h.textContent.replace(/ /g, "_"));
    const filter = document.getElementById("plate-filter"), count = document.getElementById("plate-count");
    filter.addEventListener("input", () => {
      const text = filter.value.trim().toLowerCase();
      const m = text.match(/^([a-z_]+)\s*(<=|>=|<|>|=)\s*(-?[\d.]+)$/);
      const col = m ? names.indexOf(m[1]) : -1;
      let shown = 0;
      for (const r of rows) {
        let keep;
        if (col >= 0) {
          const v = r._keys[col], x = Number(m[3]);
          keep = v !== null && ({ "<": v < x, ">": v > x, "<=": v <= x, ">=": v >= x, "=": v === x })[m[2]];
        } else keep = !text || r.textContent.toLowerCase().includes(text);
        r.style.display = keep ? "" : "none";
        if (keep) shown++;
      }
      count.textContent = shown.toLocaleString("en") + " of " + rows.length.toLocaleString("en") + " plates";
    });
  }

  setUpPlateTable();
  if (typeof DecompressionStream === "undefined") {
    status.textContent = "this browser cannot open the mesh arrays (no DecompressionStream): the tables still work";
    api.error = status.textContent;
    return;
  }
  const t0 = performance.now();
  loadMesh().then((mesh) => {
    start(mesh);
    api.loadMs = performance.now() - t0;
  }).catch((err) => {
    api.error = String(err && err.message || err);
    status.textContent = "the 3D view could not start: " + api.error;
    console.warn(status.textContent);
  });
})();
