// kinlab's live 3D view: the browser side of kinlab.notebook.live.LiveView.
//
// The kernel sends the rig once (rest mesh, faces, skinning influences, bone shapes) and then,
// per pose, only the bone matrices (n x 16 float32, column-major: T[i] maps rest-space points
// to posed ones).  The GPU skins: linear blend or dual quaternion, in the vertex shader.  A baked
// clip (bone matrices at a frame rate) plays here at the display rate without round trips.
//
// The view's element carries data-kinlab-frame, bumped each time a new pose is drawn, and an
// `el.kinlab` object that tests and benchmarks read (bone matrices as uploaded, skinned vertices
// read back from the GPU, pixel statistics, screen positions of goals).

import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";

// -- typed views of the binary buffers (DataView from ipywidgets) -----------------------------

function typed(Type, dv) {
  if (!dv || !dv.byteLength) return new Type(0);
  const n = dv.byteLength / Type.BYTES_PER_ELEMENT;
  if (dv.byteOffset % Type.BYTES_PER_ELEMENT === 0) return new Type(dv.buffer, dv.byteOffset, n);
  return new Type(dv.buffer.slice(dv.byteOffset, dv.byteOffset + dv.byteLength));
}
const f32 = (dv) => typed(Float32Array, dv);
const u8 = (dv) => typed(Uint8Array, dv);
const u16 = (dv) => typed(Uint16Array, dv);
const u32 = (dv) => typed(Uint32Array, dv);

// -- skinning in the vertex shader ------------------------------------------------------------

const BONE_GLSL = `
uniform highp sampler2D klBones;  // 4 texels per bone: the columns of T[i]
uniform highp sampler2D klDual;   // 2 texels per bone: real and dual unit quaternion (x, y, z, w)
mat4 klBone(int i) {
  return mat4(texelFetch(klBones, ivec2(0, i), 0), texelFetch(klBones, ivec2(1, i), 0),
              texelFetch(klBones, ivec2(2, i), 0), texelFetch(klBones, ivec2(3, i), 0));
}
vec4 klDualPart(int i, int part) { return texelFetch(klDual, ivec2(part, i), 0); }`;

// The headlight shading of skinnedMaterial, for a colour and a view-space normal and position.
const SHADE_GLSL = `
vec3 klLit(vec3 color, vec3 N, vec3 mv) {
  float d = abs(dot(normalize(N), normalize(-mv)));
  return color * (0.38 + 0.62 * d) + 0.18 * pow(d, 24.0);
}`;

// GLSL for `slots` groups of four influences (attributes klI<g>: bone indices, klW<g>: weights,
// sorted so that klI0.x is the vertex's most weighted bone: the DQS sign pivot).
function skinningGLSL(slots) {
  const attrs = [];
  const lbs = [];
  const dqs = [];
  for (let g = 0; g < slots; g++) {
    attrs.push(`in vec4 klI${g};`, `in vec4 klW${g};`);
    for (const c of "xyzw") {
      lbs.push(`M += klW${g}.${c} * klBone(int(klI${g}.${c}));`);
      dqs.push(`klBlend(int(klI${g}.${c}), klW${g}.${c}, r0, br, bd);`);
    }
  }
  return `${BONE_GLSL}
uniform int klMethod;             // 0 linear blend, 1 dual quaternion
${attrs.join("\n")}
void klBlend(int i, float w, vec4 r0, inout vec4 br, inout vec4 bd) {
  vec4 r = klDualPart(i, 0);
  vec4 d = klDualPart(i, 1);
  float s = dot(r, r0) < 0.0 ? -w : w;  // antipodality: align with the pivot bone
  br += s * r;
  bd += s * d;
}
void klSkin(inout vec3 p, inout vec3 n) {
  if (klMethod == 0) {
    mat4 M = mat4(0.0);
    ${lbs.join("\n    ")}
    p = (M * vec4(p, 1.0)).xyz;
    n = mat3(M) * n;
  } else {
    vec4 r0 = klDualPart(int(klI0.x), 0);
    vec4 br = vec4(0.0), bd = vec4(0.0);
    ${dqs.join("\n    ")}
    float len = length(br);
    if (len == 0.0) len = 1.0;
    br /= len;
    bd /= len;
    vec3 v = br.xyz;
    float w = br.w;
    p = p + 2.0 * cross(v, cross(v, p) + w * p) + 2.0 * (w * bd.xyz - bd.w * v + cross(v, bd.xyz));
    n = n + 2.0 * cross(v, cross(v, n) + w * n);
  }
}
`;
}

// A skinned, lit material.  Lighting is computed per vertex (a headlight, two-sided, with a
// little specular): without a GPU (software WebGL) the cost of a frame is per pixel, so the
// fragment stage only writes the interpolated colour.
function skinnedMaterial(uniforms, slots, { opacity = 1, closed = false } = {}) {
  return new THREE.ShaderMaterial({
    glslVersion: THREE.GLSL3,
    uniforms,
    vertexColors: true,
    side: closed ? THREE.FrontSide : THREE.DoubleSide, // a closed mesh hides its back faces
    transparent: opacity < 1,
    defines: { KL_OPACITY: opacity.toFixed(4) },
    vertexShader: `${skinningGLSL(slots)}${SHADE_GLSL}
out vec3 klShade;
void main() {
  vec3 p = position, n = normal;
  klSkin(p, n);
  vec4 mv = modelViewMatrix * vec4(p, 1.0);
  klShade = klLit(color, normalMatrix * n, mv.xyz);
  gl_Position = projectionMatrix * mv;
}`,
    fragmentShader: `in vec3 klShade;
out vec4 klColor;
void main() { klColor = vec4(klShade, KL_OPACITY); }`,
  });
}

// Skinned rest positions written as colours into a float target, one pixel per vertex: the
// same klSkin as the drawn mesh, so tests compare the GPU's skinning with kinlab's.
function readbackMaterial(uniforms, slots, width, height) {
  return new THREE.ShaderMaterial({
    glslVersion: THREE.GLSL3,
    uniforms: { ...uniforms, klSize: { value: new THREE.Vector2(width, height) } },
    vertexShader: `${skinningGLSL(slots)}
uniform vec2 klSize;
out vec3 klOut;
void main() {
  vec3 p = position, n = normal;
  klSkin(p, n);
  klOut = p;
  vec2 px = vec2(float(gl_VertexID % int(klSize.x)), float(gl_VertexID / int(klSize.x))) + 0.5;
  gl_Position = vec4(2.0 * px / klSize - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}`,
    fragmentShader: `in vec3 klOut;
out vec4 klColor;
void main() { klColor = vec4(klOut, 1.0); }`,
  });
}

// Markers that follow bones on the GPU, so a new pose uploads nothing but the bone matrices.
// Spheres (instanced): one per rest-space centre klAt, moved by bone klOf.  Lines: each vertex at
// its rest-space position moved by its bone klOf (bone n, the identity, for a fixed end).
function followMaterial(uniforms, color, lit) {
  return new THREE.ShaderMaterial({
    glslVersion: THREE.GLSL3,
    uniforms: { klBones: uniforms.klBones, klColor: { value: rgb(color) } },
    vertexShader: `${BONE_GLSL}${SHADE_GLSL}
uniform vec3 klColor;
in float klOf;
${lit ? "in vec3 klAt;" : ""}
out vec3 klShade;
void main() {
  mat4 M = klBone(int(klOf));
  ${lit ? "vec4 mv = modelViewMatrix * (M * vec4(klAt, 1.0) + vec4(position, 0.0));" : ""}
  ${lit ? "klShade = klLit(klColor, normalMatrix * normal, mv.xyz);" : ""}
  ${lit ? "" : "vec4 mv = modelViewMatrix * (M * vec4(position, 1.0)); klShade = klColor;"}
  gl_Position = projectionMatrix * mv;
}`,
    fragmentShader: `in vec3 klShade;
out vec4 klColor;
void main() { klColor = vec4(klShade, 1.0); }`,
  });
}

function setInfluences(geometry, index, weight, k) {
  // index, weight: (nv, k) with k a multiple of 4, interleaved per vertex
  const nv = index.length / k;
  for (let g = 0; g < k / 4; g++) {
    const I = new Float32Array(4 * nv);
    const Wt = new Float32Array(4 * nv);
    for (let v = 0; v < nv; v++) {
      for (let c = 0; c < 4; c++) {
        I[4 * v + c] = index[k * v + 4 * g + c];
        Wt[4 * v + c] = weight[k * v + 4 * g + c];
      }
    }
    geometry.setAttribute(`klI${g}`, new THREE.BufferAttribute(I, 4));
    geometry.setAttribute(`klW${g}`, new THREE.BufferAttribute(Wt, 4));
  }
}

// Unit dual quaternions (x, y, z, w) of rigid 4x4 column-major matrices, 8 floats per bone.
function dualQuaternions(M, out) {
  const m = new THREE.Matrix4();
  const q = new THREE.Quaternion();
  for (let i = 0; i < M.length / 16; i++) {
    m.fromArray(M, 16 * i);
    q.setFromRotationMatrix(m);
    const [tx, ty, tz] = [M[16 * i + 12], M[16 * i + 13], M[16 * i + 14]];
    const o = 8 * i;
    out[o] = q.x;
    out[o + 1] = q.y;
    out[o + 2] = q.z;
    out[o + 3] = q.w;
    // dual part: 1/2 (t, 0) * q
    out[o + 4] = 0.5 * (tx * q.w + ty * q.z - tz * q.y);
    out[o + 5] = 0.5 * (-tx * q.z + ty * q.w + tz * q.x);
    out[o + 6] = 0.5 * (tx * q.y - ty * q.x + tz * q.w);
    out[o + 7] = -0.5 * (tx * q.x + ty * q.y + tz * q.z);
  }
}

const rgb = (c) => new THREE.Color(c[0], c[1], c[2]);

class View {
  constructor(model, el) {
    this.model = model;
    this.el = el;
    this.frame = 0;
    // drags: seq -> times (ms, performance.now) of the pointer event, the send, the answer's arrival
    this.latencies = { drag: [], trace: [] };
    this.dragSent = new Map();
    this.dragSeq = model.get("solved"); // seqs only grow: a reloaded page continues after the kernel's
    this.dragNext = null; // a newer goal waiting for the answer to the one in flight
    this.dragging = null;
    this.play = { frames: 0, started: 0, lastSync: 0, t0: 0, time0: 0 };
    this.disposers = [];
    el.classList.add("kinlab-live");
    el.dataset.kinlabFrame = "0";
    el.dataset.kinlabId = model.get("view_id");
    el.style.cssText += "display:block;width:100%;min-width:0;flex:1 1 100%;box-sizing:border-box;";

    this.box = document.createElement("div");
    this.box.style.cssText = "position:relative;width:100%;line-height:0;";
    this.canvas = document.createElement("canvas");
    this.canvas.style.cssText = "width:100%;display:block;border:1px solid #ddd;box-sizing:border-box;touch-action:none;";
    this.box.appendChild(this.canvas);
    el.appendChild(this.box);

    // no MSAA: with software WebGL (SwiftShader, no GPU) it multiplies the cost of a frame
    const antialias = model.get("antialias");
    const gl = this.canvas.getContext("webgl2", { antialias, preserveDrawingBuffer: false });
    if (!gl) {
      this.box.textContent = "WebGL 2 is not available in this browser: kinlab falls back to pictures.";
      model.set("webgl", false);
      model.save_changes();
      this.renderer = null;
      return;
    }
    this.renderer = new THREE.WebGLRenderer({ canvas: this.canvas, context: gl, antialias });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.autoClear = false;
    this.build();
    this.controls();
    this.listen();
    this.resize();
    this.resetCamera();
    el.kinlab = this.api();
  }

  // -- scene ----------------------------------------------------------------------------------

  build() {
    const model = this.model;
    const style = model.get("look");
    this.main = new THREE.Scene();
    this.main.background = rgb(style.background);
    this.overlay = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(30, 4 / 3, 0.01, 100);
    this.uniforms = {
      klBones: { value: null },
      klDual: { value: null },
      klMethod: { value: 0 },
    };
    this.setBoneCount(model.get("skeleton").n_bones || 0);
    this.buildMesh();
    this.buildSkeleton();
    this.buildMarkers();
    this.showPose();
    this.setGoals();
    this.setPaths();
    this.setColors();
    this.uniforms.klMethod.value = model.get("method") === "dqs" ? 1 : 0;
    this.updateDual();
  }

  setBoneCount(n) {
    // one row per bone, and row n the identity (what a mesh without weights follows)
    this.n = n;
    this.boneData = new Float32Array(16 * (n + 1));
    this.boneData.set([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], 16 * n);
    this.dualData = new Float32Array(8 * (n + 1));
    this.dualData[8 * n + 3] = 1;
    for (const [name, data, w] of [["klBones", this.boneData, 4], ["klDual", this.dualData, 2]]) {
      const tex = new THREE.DataTexture(data, w, n + 1, THREE.RGBAFormat, THREE.FloatType);
      tex.minFilter = tex.magFilter = THREE.NearestFilter;
      tex.needsUpdate = true;
      this.uniforms[name].value = tex;
    }
  }

  buildMesh() {
    const mesh = this.model.get("mesh");
    if (this.mesh) {
      this.main.remove(this.mesh);
      this.mesh.geometry.dispose();
      this.mesh.material.dispose();
    }
    this.mesh = null;
    if (!mesh || !mesh.positions) return;
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(f32(mesh.positions), 3));
    geometry.setAttribute("normal", new THREE.BufferAttribute(f32(mesh.normals), 3));
    geometry.setIndex(new THREE.BufferAttribute(u32(mesh.faces), 1));
    const nv = geometry.attributes.position.count;
    geometry.setAttribute("color", new THREE.BufferAttribute(new Uint8Array(3 * nv).fill(220), 3, true));
    setInfluences(geometry, u16(mesh.influence_bones), f32(mesh.influence_weights), mesh.influences);
    this.skinGeometry = geometry; // one vertex per mesh vertex (what the read-back skins)
    let drawn = geometry;
    if (mesh.shading === "flat") {
      drawn = geometry.toNonIndexed(); // each face its own corners, normals of the face
      drawn.computeVertexNormals();
    }
    const material = skinnedMaterial(this.uniforms, mesh.influences / 4, {
      opacity: mesh.opacity,
      closed: mesh.closed && mesh.opacity >= 1,
    });
    this.mesh = new THREE.Mesh(drawn, material);
    this.mesh.frustumCulled = false; // the rest-pose bounds say nothing about the posed mesh
    this.main.add(this.mesh);
    this.slots = mesh.influences / 4;
  }

  buildSkeleton() {
    const skel = this.model.get("skeleton");
    this.restTails = f32(skel.rest_tails);
    this.restTips = f32(skel.rest_tips);
    this.bones = null;
    if (!skel.bone_positions) return;
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(f32(skel.bone_positions), 3));
    geometry.setAttribute("color", new THREE.BufferAttribute(u8(skel.bone_colors), 3, true));
    const owner = u16(skel.bone_of_vertex);
    const I = new Float32Array(4 * owner.length);
    const Wt = new Float32Array(4 * owner.length);
    owner.forEach((b, v) => {
      I[4 * v] = b;
      Wt[4 * v] = 1;
    });
    geometry.setAttribute("klI0", new THREE.BufferAttribute(I, 4));
    geometry.setAttribute("klW0", new THREE.BufferAttribute(Wt, 4));
    geometry.computeVertexNormals();
    const uniforms = { ...this.uniforms, klMethod: { value: 0 } }; // bones are rigid: always LBS
    this.bones = new THREE.Mesh(geometry, skinnedMaterial(uniforms, 1, { closed: true }));
    this.bones.frustumCulled = false;
    this.overlay.add(this.bones);
  }

  // spheres at rest-space centres P (k x 3), centre j following bone bones[j] (bone n: fixed)
  followingSpheres(P, bones, radius, color) {
    const geometry = new THREE.InstancedBufferGeometry().copy(new THREE.SphereGeometry(radius, 16, 10));
    geometry.setAttribute("klAt", new THREE.InstancedBufferAttribute(Float32Array.from(P), 3));
    geometry.setAttribute("klOf", new THREE.InstancedBufferAttribute(Float32Array.from(bones), 1));
    geometry.instanceCount = bones.length;
    const mesh = new THREE.Mesh(geometry, followMaterial(this.uniforms, color, true));
    mesh.frustumCulled = false;
    mesh.visible = bones.length > 0;
    this.overlay.add(mesh);
    return mesh;
  }

  buildMarkers() {
    const style = this.model.get("look");
    const r = style.radius;
    const skel = this.model.get("skeleton");
    const all = Array.from({ length: this.n }, (_, i) => i);
    if (skel.bone_positions) this.followingSpheres(this.restTails, all, 0.018 * r, [1, 1, 1]); // joints
    this.effectorBones = this.model.get("effectors");
    const k = this.effectorBones.length;
    const tips = this.effectorBones.flatMap((b) => Array.from(this.restTips.subarray(3 * b, 3 * b + 3)));
    this.followingSpheres(tips, this.effectorBones, 0.022 * r, style.effector);
    this.goalSpheres = this.followingSpheres(new Float32Array(3 * k), new Array(k).fill(this.n), 0.032 * r, style.goal);
    // goal lines: from the effector's tip (following its bone) to the goal (fixed: bone n)
    const lines = new THREE.BufferGeometry();
    const ends = new Float32Array(6 * Math.max(k, 1));
    const of = new Float32Array(2 * Math.max(k, 1)).fill(this.n);
    this.effectorBones.forEach((b, j) => {
      ends.set(this.restTips.subarray(3 * b, 3 * b + 3), 6 * j);
      of[2 * j] = b;
    });
    lines.setAttribute("position", new THREE.BufferAttribute(ends, 3));
    lines.setAttribute("klOf", new THREE.BufferAttribute(of, 1));
    this.goalLines = new THREE.LineSegments(lines, followMaterial(this.uniforms, style.goal, false));
    this.goalLines.frustumCulled = false;
    this.overlay.add(this.goalLines);
    this.pathLines = null;
    this.keySpheres = null;
  }

  // -- state from the kernel ------------------------------------------------------------------

  setMatrices(M) {
    if (M.length !== 16 * this.n) return;
    // a new pose uploads the bone matrices only: joints, effectors and goal lines follow them on
    // the GPU, and the dual quaternions are made only while dual quaternion skinning shows
    this.boneData.set(M);
    this.uniforms.klBones.value.needsUpdate = true;
    this.dualStale = true;
    this.updateDual();
    this.posedTips = this.transform(this.restTips);
    this.poseDirty = true;
    this.requestRender();
  }

  showPose() {
    this.setMatrices(f32(this.model.get("matrices")));
    this.shown = -1; // the kernel's pose, not a clip frame
  }

  updateDual() {
    if (!this.dualStale || this.uniforms.klMethod.value !== 1) return;
    dualQuaternions(this.boneData.subarray(0, 16 * this.n), this.dualData); // row n stays the identity
    this.uniforms.klDual.value.needsUpdate = true;
    this.dualStale = false;
  }

  transform(P) {
    // P: (n, 3) rest-space points, one per bone -> posed by that bone's matrix
    const out = new Float32Array(P.length);
    const B = this.boneData;
    for (let i = 0; i < P.length / 3; i++) {
      const [x, y, z] = [P[3 * i], P[3 * i + 1], P[3 * i + 2]];
      for (let r = 0; r < 3; r++) {
        out[3 * i + r] = B[16 * i + r] * x + B[16 * i + 4 + r] * y + B[16 * i + 8 + r] * z + B[16 * i + 12 + r];
      }
    }
    return out;
  }

  setGoals() {
    const G = f32(this.model.get("goals"));
    const k = this.effectorBones.length;
    const shown = G.length === 3 * k && k > 0;
    this.goalSpheres.visible = this.goalLines.visible = shown;
    if (!shown) return this.requestRender();
    const local = this.goals;
    this.goals = Float32Array.from(G);
    if (this.dragging && local) {
      // the goal under the pointer stays where the pointer put it
      const j = this.dragging.k;
      this.goals.set(local.slice(3 * j, 3 * j + 3), 3 * j);
    }
    this.placeGoals();
  }

  placeGoals(draw = true) {
    const at = this.goalSpheres.geometry.attributes.klAt;
    at.array.set(this.goals);
    at.needsUpdate = true;
    this.updateGoalLines();
    if (draw) this.requestRender();
    else this.goalTimer ??= setTimeout(() => this.requestRender(), 100); // if the answer is slow
  }

  updateGoalLines() {
    if (!this.goals) return;
    const pos = this.goalLines.geometry.attributes.position;
    this.effectorBones.forEach((b, j) => pos.array.set(this.goals.subarray(3 * j, 3 * j + 3), 6 * j + 3));
    pos.needsUpdate = true;
  }

  setPaths() {
    const paths = this.model.get("paths");
    for (const obj of [this.pathLines, this.keySpheres]) {
      if (obj) {
        this.overlay.remove(obj);
        obj.geometry.dispose();
        obj.material.dispose();
      }
    }
    this.pathLines = this.keySpheres = null;
    if (!paths || !paths.points) return this.requestRender();
    const P = f32(paths.points);
    const m = paths.samples;
    const seg = [];
    for (let s = 0; s < P.length / 3 / m; s++) {
      for (let i = 0; i < m - 1; i++) {
        const a = 3 * (s * m + i);
        seg.push(P[a], P[a + 1], P[a + 2], P[a + 3], P[a + 4], P[a + 5]);
      }
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(seg), 3));
    const color = rgb(this.model.get("look").path);
    this.pathLines = new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color }));
    this.overlay.add(this.pathLines);
    const K = f32(paths.keys);
    const fixed = new Array(K.length / 3).fill(this.n);
    this.keySpheres = this.followingSpheres(K, fixed, 0.014 * this.model.get("look").radius, this.model.get("look").path);
    this.requestRender();
  }

  setColors() {
    if (!this.mesh) return;
    const C = u8(this.model.get("colors"));
    const attr = this.skinGeometry.attributes.color;
    if (C.length !== attr.array.length) return;
    attr.array.set(C);
    attr.needsUpdate = true;
    const drawn = this.mesh.geometry;
    if (drawn !== this.skinGeometry) {
      const index = this.skinGeometry.index.array;
      const out = drawn.attributes.color.array;
      for (let c = 0; c < index.length; c++) out.set(C.subarray(3 * index[c], 3 * index[c] + 3), 3 * c);
      drawn.attributes.color.needsUpdate = true;
    }
    this.requestRender();
  }

  // -- baked clip -----------------------------------------------------------------------------

  clipFrame(t) {
    const clip = this.model.get("clip");
    if (!clip || !clip.n_frames) return null;
    const i = Math.min(clip.n_frames - 1, Math.max(0, Math.round((t - clip.start) * clip.fps)));
    return i;
  }

  showClipAt(t) {
    const clip = this.model.get("clip");
    const i = this.clipFrame(t);
    if (i === null) return;
    if (!this.clipData || this.clipData.source !== clip.matrices) {
      this.clipData = { source: clip.matrices, M: f32(clip.matrices) };
    }
    const size = 16 * this.n;
    this.setMatrices(this.clipData.M.subarray(size * i, size * (i + 1)));
    this.shown = i;
    this.setCaption(clip.captions ? clip.captions[i] : "");
  }

  setCaption(text) {
    if (!this.caption) {
      this.caption = document.createElement("div");
      this.caption.className = "kinlab-caption";
      this.caption.style.cssText =
        "position:absolute;left:8px;bottom:8px;font:12px sans-serif;line-height:1.2;color:#333;" +
        "background:rgba(255,255,255,.7);padding:2px 4px;pointer-events:none;display:none;";
      this.box.appendChild(this.caption);
    }
    if (this.caption.textContent === (text || "")) return; // no DOM change (a relayout) per frame
    this.caption.textContent = text || "";
    this.caption.style.display = text ? "" : "none";
  }

  startPlaying() {
    const clip = this.model.get("clip");
    if (!clip || !clip.n_frames) return;
    const now = performance.now();
    const end = clip.start + (clip.n_frames - 1) / clip.fps;
    let time = this.model.get("time");
    if (time >= end - 1e-9) time = clip.start;
    Object.assign(this.play, { t0: now, time0: time, frames: 0, started: now, lastSync: now, last: -1 });
    const step = (now) => {
      if (!this.model.get("playing") || !this.renderer) return;
      const clip = this.model.get("clip");
      const end = clip.start + (clip.n_frames - 1) / clip.fps;
      let t = this.play.time0 + (now - this.play.t0) / 1000;
      let done = false;
      if (t > end) {
        if (this.model.get("loop") && end > clip.start) {
          t = clip.start + ((t - clip.start) % (end - clip.start));
        } else {
          t = end;
          done = true;
        }
      }
      this.playTime = t;
      const i = this.clipFrame(t);
      if (i !== this.play.last) {
        this.play.last = i;
        this.play.frames += 1;
        this.showClipAt(t);
        this.drawNow(); // in this animation frame, not the next
      }
      // the kernel (and a time slider linked in the browser) hear of the time now and then
      if (done || now - this.play.lastSync > 250) {
        this.play.lastSync = now;
        this.ownTime = true;
        this.model.set("time", t);
        if (done) this.model.set("playing", false);
        this.model.save_changes();
        this.ownTime = false;
      }
      if (!done) this.playHandle = requestAnimationFrame(step);
    };
    this.playHandle = requestAnimationFrame(step);
  }

  // -- camera, mouse --------------------------------------------------------------------------

  controls() {
    this.orbit = new OrbitControls(this.camera, this.canvas);
    this.orbit.enableDamping = false;
    this.orbit.addEventListener("change", () => this.requestRender());
    const reset = document.createElement("button");
    reset.textContent = "⟲";
    reset.title = "reset the view";
    reset.className = "kinlab-reset";
    reset.style.cssText =
      "position:absolute;top:6px;right:6px;line-height:1;font-size:16px;padding:2px 6px;cursor:pointer;" +
      "background:rgba(255,255,255,.8);border:1px solid #bbb;border-radius:3px;";
    reset.addEventListener("click", () => this.resetCamera());
    this.box.appendChild(reset);
  }

  resetCamera() {
    const frame = this.model.get("camera");
    const center = new THREE.Vector3(...frame.center);
    const radius = Math.max(frame.radius, 1e-3);
    const fov = 30;
    const half = Math.atan(Math.tan(THREE.MathUtils.degToRad(fov / 2)) * Math.min(1, this.aspect || 4 / 3));
    const dir = new THREE.Vector3(0.55, 0.35, 1).normalize();
    this.camera.fov = fov;
    this.camera.position.copy(center).addScaledVector(dir, (1.1 * radius) / Math.sin(half));
    this.camera.up.set(0, 1, 0);
    this.camera.near = radius * 0.01;
    this.camera.far = radius * 100;
    this.camera.updateProjectionMatrix();
    if (this.orbit) {
      this.orbit.target.copy(center);
      this.orbit.update();
    }
    this.camera.lookAt(center);
    this.requestRender();
  }

  pointer(e) {
    const r = this.canvas.getBoundingClientRect();
    return new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
  }

  screenOf(p) {
    const r = this.canvas.getBoundingClientRect();
    const v = new THREE.Vector3(...p).project(this.camera);
    return { x: r.left + ((v.x + 1) / 2) * r.width, y: r.top + ((1 - v.y) / 2) * r.height };
  }

  pickGoal(e) {
    if (!this.model.get("draggable") || !this.goals || !this.goalSpheres.visible) return null;
    let best = null;
    let bestD = 14; // pixels
    for (let j = 0; j < this.goals.length / 3; j++) {
      const s = this.screenOf(this.goals.slice(3 * j, 3 * j + 3));
      const d = Math.hypot(s.x - e.clientX, s.y - e.clientY);
      if (d < bestD) [best, bestD] = [j, d];
    }
    return best;
  }

  listen() {
    const box = this.box;
    const on = (target, type, fn, opts) => {
      target.addEventListener(type, fn, opts);
      this.disposers.push(() => target.removeEventListener(type, fn, opts));
    };
    on(box, "pointerdown", (e) => {
      const k = this.pickGoal(e);
      if (k === null) return;
      e.stopPropagation();
      e.preventDefault();
      const p = new THREE.Vector3(...this.goals.slice(3 * k, 3 * k + 3));
      const normal = this.camera.getWorldDirection(new THREE.Vector3());
      this.dragging = { k, plane: new THREE.Plane().setFromNormalAndCoplanarPoint(normal, p), id: e.pointerId };
      box.setPointerCapture(e.pointerId);
    }, { capture: true });
    // pointerrawupdate (Chromium) comes as soon as the pointer moves; pointermove waits for the
    // next animation frame, which costs up to a frame where frames are slow (software WebGL)
    const raw = "onpointerrawupdate" in window;
    const move = (e) => {
      if (!this.dragging) return;
      e.stopPropagation();
      const ray = new THREE.Raycaster();
      ray.setFromCamera(this.pointer(e), this.camera);
      const hit = ray.ray.intersectPlane(this.dragging.plane, new THREE.Vector3());
      if (!hit) return;
      this.goals.set([hit.x, hit.y, hit.z], 3 * this.dragging.k);
      this.placeGoals(this.dragSent.size === 0); // with a solve in flight the goal is drawn with its answer
      this.sendDrag(false, e.timeStamp);
    };
    on(box, raw ? "pointerrawupdate" : "pointermove", move, { capture: true });
    if (raw) on(box, "pointermove", (e) => this.dragging && e.stopPropagation(), { capture: true });
    const up = (e) => {
      if (!this.dragging) return;
      e.stopPropagation();
      this.sendDrag(true, e.timeStamp);
      box.releasePointerCapture(this.dragging.id);
      this.dragging = null;
    };
    on(box, "pointerup", up, { capture: true });
    on(box, "pointercancel", up, { capture: true });

    const m = this.model;
    const handlers = {
      "change:matrices": () => {
        this.received = (this.received ?? 0) + 1; // poses that arrived (a stream's delivery rate)
        if (m.get("source") === "pose") this.showPose();
      },
      "change:goals": () => this.setGoals(),
      "change:colors": () => this.setColors(),
      "change:mesh": () => {
        this.buildMesh(); // new weights: new influences
        this.setColors();
        this.poseDirty = true;
        this.requestRender();
      },
      "change:paths": () => this.setPaths(),
      "change:method": () => {
        this.uniforms.klMethod.value = m.get("method") === "dqs" ? 1 : 0;
        this.updateDual();
        this.poseDirty = true;
        this.requestRender();
      },
      "change:camera": () => this.resetCamera(),
      "change:clip": () => {
        if (m.get("source") === "clip") this.showClipAt(this.playTime ?? m.get("time"));
      },
      "change:source": () => {
        if (m.get("source") === "clip") this.showClipAt(m.get("time"));
        else {
          this.setCaption("");
          this.showPose();
        }
      },
      "change:time": () => {
        if (this.ownTime) return;
        if (m.get("playing")) {
          // while playing, a linked slider echoes the time back (rounded to its step): only a
          // real jump (someone scrubbing) moves the playback
          if (Math.abs(m.get("time") - (this.playTime ?? 0)) < 0.25) return;
          Object.assign(this.play, { t0: performance.now(), time0: m.get("time") });
        }
        this.playTime = m.get("time");
        if (m.get("source") === "clip") this.showClipAt(m.get("time"));
      },
      "change:playing": () => {
        if (m.get("playing")) this.startPlaying();
        else cancelAnimationFrame(this.playHandle);
      },
      "change:solved": () => {
        const seq = m.get("solved");
        const trace = this.dragSent.get(seq);
        if (trace) {
          trace.arrive = performance.now();
          this.answer = trace; // timed when its pose is drawn
        }
        this.answered(seq);
      },
    };
    // A message from the kernel sets several attributes, then fires "change" once: draw a new
    // pose right away rather than on the next animation frame (one frame less of latency).
    handlers.change = () => {
      if (this.poseDirty) this.drawNow();
    };
    for (const [event, fn] of Object.entries(handlers)) {
      m.on(event, fn);
      this.disposers.push(() => m.off(event, fn));
    }
    this.resizer = new ResizeObserver(() => this.resize());
    this.resizer.observe(this.el);
    if (m.get("playing")) this.startPlaying();
    else if (m.get("source") === "clip") this.showClipAt(m.get("time"));
  }

  // One drag request in flight: a newer goal waits (replacing any older one waiting) and is sent
  // the moment the answer comes, so the kernel always solves the newest goal and no queue builds
  // up in the server or the kernel.  An answer that never comes (the kernel served a slider
  // instead, or the solve failed) frees the slot after a while.
  sendDrag(done, stamp) {
    const k = this.dragging.k;
    const position = Array.from(this.goals.slice(3 * k, 3 * k + 3));
    this.dragNext = { goal: k, position, done: done || Boolean(this.dragNext?.done), stamp };
    if (this.dragSent.size === 0) this.flushDrag();
  }

  flushDrag() {
    const next = this.dragNext;
    if (!next) return;
    this.dragNext = null;
    const seq = ++this.dragSeq;
    const { stamp, ...drag } = next;
    this.model.set("drag", { ...drag, seq });
    this.model.save_changes();
    this.dragSent.set(seq, { seq, move: stamp, sent: performance.now() });
    clearTimeout(this.dragTimer);
    this.dragTimer = setTimeout(() => this.answered(this.dragSeq), 1000);
  }

  answered(seq) {
    for (const s of this.dragSent.keys()) if (s <= seq) this.dragSent.delete(s);
    if (this.dragSent.size) return;
    clearTimeout(this.dragTimer);
    if (this.dragNext) this.flushDrag();
    else this.requestRender(); // goals moved while the last solve was in flight
  }

  resize() {
    if (!this.renderer) return;
    const [w, h] = this.model.get("size");
    // the width the cell gives us: measured on the parent, so the canvas's own size can never
    // feed back into it (no layout loop); 0 while the cell is not laid out (keep the last size)
    const parent = this.el.parentElement;
    if (parent && parent !== this.observed) {
      this.resizer.observe(parent); // attached only after render: watch the parent from then on
      this.observed = parent;
    }
    const room = parent ? parent.clientWidth : this.el.clientWidth;
    if (!room && this.aspect) return;
    const width = Math.max(Math.min(room || w, w), 120);
    const height = Math.round((width * h) / w);
    this.aspect = w / h;
    this.box.style.maxWidth = `${w}px`;
    this.renderer.setSize(width, height, false);
    this.canvas.style.height = `${height}px`;
    this.camera.aspect = this.aspect;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  drawNow() {
    cancelAnimationFrame(this.scheduled);
    this.scheduled = 0;
    this.draw();
  }

  requestRender() {
    if (this.scheduled || !this.renderer) return;
    this.scheduled = requestAnimationFrame(() => {
      this.scheduled = 0;
      this.draw();
    });
  }

  draw() {
    const now = performance.now();
    clearTimeout(this.goalTimer);
    this.goalTimer = null;
    const r = this.renderer;
    r.clear();
    r.render(this.main, this.camera);
    r.clearDepth(); // bones, joints and goals show through the mesh ("x-ray")
    r.render(this.overlay, this.camera);
    if (this.poseDirty) {
      this.poseDirty = false;
      this.frame += 1;
      this.el.dataset.kinlabFrame = String(this.frame);
      this.el.dataset.kinlabPose = String(this.model.get("pose_id"));
      const trace = this.answer;
      if (trace) {
        trace.drawn = now;
        this.latencies.drag.push(now - trace.move);
        this.latencies.trace.push(trace);
        this.answer = null;
      }
    }
  }

  // -- what tests and benchmarks read -----------------------------------------------------------

  api() {
    return {
      frame: () => this.frame,
      draggable: () => Boolean(this.model.get("draggable") && this.goals && this.goalSpheres.visible),
      pendingDrags: () => this.dragSent.size + (this.dragNext ? 1 : 0),
      received: () => this.received ?? 0,
      shownFrame: () => this.shown,
      boneMatrices: () => Array.from(this.boneData.subarray(0, 16 * this.n)),
      method: () => this.uniforms.klMethod.value,
      camera: () => this.camera.position.toArray(),
      latencies: () => this.latencies,
      playStats: () => ({ ...this.play, now: performance.now() }),
      goalScreen: (k) => this.screenOf(this.goals.slice(3 * k, 3 * k + 3)),
      goals: () => Array.from(this.goals || []),
      effectorTips: () => this.effectorBones.map((b) => Array.from(this.posedTips.slice(3 * b, 3 * b + 3))),
      pixelStats: () => this.pixelStats(),
      drawTime: (n) => {
        // ms per frame drawn, waiting for the GPU (reading one pixel back): what a pose costs
        const gl = this.renderer.getContext();
        const px = new Uint8Array(4);
        const t0 = performance.now();
        for (let i = 0; i < n; i++) {
          this.draw();
          gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
        }
        return (performance.now() - t0) / n;
      },
      skinnedPositions: () => this.skinnedPositions(),
    };
  }

  pixelStats() {
    this.draw(); // read in the same task as the draw: the drawing buffer is still there
    const gl = this.renderer.getContext();
    const w = gl.drawingBufferWidth;
    const h = gl.drawingBufferHeight;
    const px = new Uint8Array(4 * w * h);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    let sum = 0;
    let sq = 0;
    let hash = 0;
    for (let i = 0; i < px.length; i += 4) {
      const v = px[i] + px[i + 1] + px[i + 2];
      sum += v;
      sq += v * v;
      hash = (hash * 31 + v) | 0;
    }
    const n = px.length / 4;
    const mean = sum / n;
    return { w, h, std: Math.sqrt(Math.max(sq / n - mean * mean, 0)), hash };
  }

  skinnedPositions() {
    if (!this.mesh) return [];
    const geometry = new THREE.BufferGeometry(); // the mesh's attributes without its faces: one point per vertex
    for (const [name, attr] of Object.entries(this.skinGeometry.attributes)) geometry.setAttribute(name, attr);
    const nv = geometry.attributes.position.count;
    const width = 256;
    const height = Math.ceil(nv / width);
    const target = new THREE.WebGLRenderTarget(width, height, { type: THREE.FloatType, depthBuffer: false });
    const points = new THREE.Points(geometry, readbackMaterial(this.uniforms, this.slots, width, height));
    const scene = new THREE.Scene();
    scene.add(points);
    points.frustumCulled = false;
    const cam = new THREE.OrthographicCamera();
    this.renderer.setRenderTarget(target);
    this.renderer.setClearColor(0x000000, 0);
    this.renderer.clear();
    this.renderer.render(scene, cam);
    const out = new Float32Array(4 * width * height);
    this.renderer.readRenderTargetPixels(target, 0, 0, width, height, out);
    this.renderer.setRenderTarget(null);
    target.dispose();
    points.material.dispose();
    const P = [];
    for (let v = 0; v < nv; v++) P.push([out[4 * v], out[4 * v + 1], out[4 * v + 2]]);
    return P;
  }

  dispose() {
    cancelAnimationFrame(this.scheduled);
    cancelAnimationFrame(this.playHandle);
    clearTimeout(this.dragTimer);
    clearTimeout(this.goalTimer);
    for (const fn of this.disposers) fn();
    if (this.resizer) this.resizer.disconnect();
    if (this.renderer) {
      this.orbit.dispose();
      for (const scene of [this.main, this.overlay]) {
        scene.traverse((obj) => {
          if (obj.geometry) obj.geometry.dispose();
          if (obj.material) obj.material.dispose();
        });
      }
      for (const u of ["klBones", "klDual"]) this.uniforms[u].value.dispose();
      this.renderer.dispose();
      this.renderer.forceContextLoss(); // browsers cap live WebGL contexts per page
      this.renderer = null;
    }
    delete this.el.kinlab;
  }
}

export function render({ model, el }) {
  const view = new View(model, el);
  return () => view.dispose();
}

export default { render };
