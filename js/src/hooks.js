// What tests and benchmarks read from a view: `el.kinlab` (bone matrices as uploaded and as
// computed, skinned vertices read back from the GPU, pixel statistics, screen positions of goals,
// latencies, playback statistics).

import * as THREE from "three";
import { readbackMaterial } from "./shaders.js";

export function testHooks(view) {
  const { scene, drag, playback, pose } = view;
  return {
    frame: () => view.frame,
    draws: () => view.draws,
    draggable: () => drag.enabled,
    pendingDrags: () => drag.pending,
    received: () => view.received,
    shownFrame: () => playback.shown,
    shownTime: () => playback.time, // the clip time shown (null before a clip played or was scrubbed)
    boneMatrices: () => Array.from(scene.boneData.subarray(0, 16 * scene.n)), // float32, as uploaded
    forwardKinematics: () => Array.from(pose.world), // double precision, the browser's last FK
    poseAngles: () => Array.from(pose.angles),
    method: () => scene.uniforms.klMethod.value,
    camera: () => view.camera.position.toArray(),
    latencies: () => drag.latencies,
    playStats: () => ({ ...playback.stats, now: performance.now() }),
    goalScreen: (k) => view.screenOf(scene.goals.slice(3 * k, 3 * k + 3)),
    goals: () => Array.from(scene.goals || []),
    effectorTips: () => {
      const tips = scene.posedTips();
      return scene.effectorBones.map((b) => Array.from(tips.slice(3 * b, 3 * b + 3)));
    },
    pixelStats: () => pixelStats(view),
    drawTime: (n) => drawTime(view, n),
    skinnedPositions: () => skinnedPositions(view),
  };
}

// ms per frame drawn, waiting for the GPU (reading one pixel back): what a pose costs
function drawTime(view, n) {
  const gl = view.renderer.getContext();
  const px = new Uint8Array(4);
  const t0 = performance.now();
  for (let i = 0; i < n; i++) {
    view.draw();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
  }
  return (performance.now() - t0) / n;
}

function pixelStats(view) {
  view.draw(); // read in the same task as the draw: the drawing buffer is still there
  const gl = view.renderer.getContext();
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

// The mesh skinned by the same shader code as drawn, one vertex per pixel of a float target.
function skinnedPositions(view) {
  const { scene, renderer } = view;
  if (!scene.mesh) return [];
  const geometry = new THREE.BufferGeometry(); // the mesh's attributes without its faces: one point per vertex
  for (const [name, attr] of Object.entries(scene.skinGeometry.attributes)) geometry.setAttribute(name, attr);
  const nv = geometry.attributes.position.count;
  const width = 256;
  const height = Math.ceil(nv / width);
  const target = new THREE.WebGLRenderTarget(width, height, { type: THREE.FloatType, depthBuffer: false });
  const points = new THREE.Points(geometry, readbackMaterial(scene.uniforms, scene.slots, width, height));
  const readback = new THREE.Scene();
  readback.add(points);
  points.frustumCulled = false;
  renderer.setRenderTarget(target);
  renderer.setClearColor(0x000000, 0);
  renderer.clear();
  renderer.render(readback, new THREE.OrthographicCamera());
  const out = new Float32Array(4 * width * height);
  renderer.readRenderTargetPixels(target, 0, 0, width, height, out);
  renderer.setRenderTarget(null);
  target.dispose();
  points.material.dispose();
  const P = [];
  for (let v = 0; v < nv; v++) P.push([out[4 * v], out[4 * v + 1], out[4 * v + 2]]);
  return P;
}
