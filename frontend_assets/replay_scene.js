// What every replay view of a recorded episode draws the same way (the labeling page's replay and
// the "A or B?" panel's two clips): the sky, the lights and the ground; and, from the replay
// route's `van` and `pad`, the van's boxes and the landing pad.

import * as THREE from "three";

/** A scene with the replay's background, hemisphere light, sun and 60 m ground. */
export function replayScene() {
  const scene = new THREE.Scene();
  scene.background = new THREE.Color("#121a21");
  scene.add(new THREE.HemisphereLight(0xdde6ef, 0x3a4a33, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(-4, -6, 10);
  scene.add(sun);
  scene.add(new THREE.Mesh(new THREE.PlaneGeometry(60, 60), new THREE.MeshLambertMaterial({ color: 0x5c7352 })));
  return scene;
}

/** The van (its boxes, MuJoCo quaternions w-first) and the pad, just above the ground. */
export function addVanAndPad(scene, rep) {
  const vanMat = new THREE.MeshLambertMaterial({ color: 0xbfc0c7 });
  for (const box of rep.van) {
    const m = new THREE.Mesh(new THREE.BoxGeometry(...box.size), vanMat);
    m.position.set(...box.pos);
    const [w, x, y, z] = box.quat;
    m.quaternion.set(x, y, z, w);
    scene.add(m);
  }
  const { centre, radius } = rep.pad;
  const pad = new THREE.Mesh(new THREE.CylinderGeometry(radius, radius, 0.02, 40),
                             new THREE.MeshLambertMaterial({ color: 0xf28c1a }));
  pad.rotation.x = Math.PI / 2;
  pad.position.set(centre[0], centre[1], centre[2] - 0.008);
  scene.add(pad);
}
