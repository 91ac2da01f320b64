// Load GLBs with three.js's GLTFLoader under node and report, per file: the clips (name,
// tracks, duration), the skinned meshes and their bones, and for every clip the world
// positions of the skeleton's bones and of a few skinned vertices after playing it to its
// end with an AnimationMixer (three.js's own skinning: SkinnedMesh.applyBoneTransform).
// node three_probe.mjs THREE_MODULE_DIR FILE.glb ...   (prints one JSON object)
import fs from "node:fs";
import path from "node:path";
import { pathToFileURL } from "node:url";

const [threeDir, ...files] = process.argv.slice(2);
const THREE = await import(pathToFileURL(path.join(threeDir, "build", "three.module.js")).href);
const { GLTFLoader } = await import(pathToFileURL(path.join(threeDir, "examples", "jsm", "loaders", "GLTFLoader.js")).href);

function load(file) {
  const buf = fs.readFileSync(file);
  const ab = buf.buffer.slice(buf.byteOffset, buf.byteOffset + buf.byteLength);
  return new Promise((ok, bad) => new GLTFLoader().parse(ab, "", ok, bad));
}

function probe(gltf) {
  const skinned = [];
  gltf.scene.traverse((o) => { if (o.isSkinnedMesh) skinned.push(o); });
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const poses = {};
  for (const clip of [null, ...gltf.animations]) {
    mixer.stopAllAction();
    if (clip) { const a = mixer.clipAction(clip); a.setLoop(THREE.LoopOnce); a.clampWhenFinished = true; a.play(); mixer.update(clip.duration + 1); }
    gltf.scene.updateMatrixWorld(true);
    const bones = {}, vertices = [];
    for (const b of skinned[0].skeleton.bones) bones[b.name] = b.getWorldPosition(new THREE.Vector3()).toArray();
    const pos = skinned[0].geometry.attributes.position;
    for (let i = 0; i < pos.count; i += Math.max(1, Math.floor(pos.count / 50))) {
      const v = new THREE.Vector3().fromBufferAttribute(pos, i);
      skinned[0].applyBoneTransform(i, v);
      vertices.push([i, ...v.applyMatrix4(skinned[0].matrixWorld).toArray()]);
    }
    poses[clip ? clip.name : "(no clip)"] = { bones, vertices };
  }
  return { clips: gltf.animations.map((c) => [c.name, c.tracks.length, c.duration]),
           skinned_meshes: skinned.map((m) => [m.name, m.skeleton.bones.length]), poses };
}

const out = {};
for (const f of files) out[f] = probe(await load(f));
console.log(JSON.stringify(out));
