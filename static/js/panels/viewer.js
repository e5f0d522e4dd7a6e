// p1: the viser 3D view in an iframe (served by the app under /viser/), plus the pose in words.

import { hexOf, nameOf } from "../colors.js";

const NOT_ASSEMBLABLE = "not assemblable: complex solution, real parts shown";
// Without a GPU (SwiftShader, llvmpipe: headless browsers, classroom VMs) every 3D frame is drawn
// on the CPU and read back by the compositor, CPU time the plots lack on a small machine (and
// this page's own thread where the view cannot have a process of its own): half the pixels and
// no multisampling make a frame about four times cheaper, at a softer picture.
const SOFTWARE_RENDERER = /swiftshader|llvmpipe|softpipe|software|basic render/i;
const SOFTWARE_DPR = 0.5;

export function createViewer(root) {
  const frame = root.querySelector("#viser-frame");
  const note = root.querySelector("#pose-note");
  const headline = root.querySelector("#pose-headline");
  const detail = root.querySelector("#pose-detail");
  const readout = root.querySelector("#pose-readout");
  const swatch = root.querySelector("#pose-swatch");
  // isolated: the 3D view runs in a process of its own (its document out of this page's reach).
  const hook = { loaded: false, loads: 0, scale: 1, isolated: false };
  fitWideViewport(frame, hook);

  frame.addEventListener("load", () => {
    if (!frame.getAttribute("src")) return;
    hook.loaded = true;
    hook.loads += 1;
    try { hook.isolated = !frame.contentWindow?.document; } catch { hook.isolated = true; }
  });

  // The lean-frames script in viser's page (app/viser_bridge.py) takes these; without it (a GPU)
  // nothing listens. The frame may have a process of its own (app/viser_bridge.py): messages only.
  const tell = (command) => frame.contentWindow?.postMessage({ upslabFrames: command }, location.origin);

  return {
    hook,
    streamFrames() { tell("stream"); },
    settleFrames() { tell("settle"); },
    update(state, changed, store) {
      if (changed.has("welcome") && store.welcome?.viser_url) {
        // Same URL after a reconnect: keep the running viewer instead of reloading it.
        const url = viewerUrl(store.welcome.viser_url);
        if (frame.getAttribute("src") !== url) frame.setAttribute("src", url);
      }
      if (!changed.has("pose") || !state.pose) return;
      const pose = state.pose;
      const solution = state.solutions?.find((s) => s.label === pose.label);
      const hasLabel = Number.isInteger(pose.label);
      swatch.style.background = hasLabel ? hexOf(solution ?? pose.label) : "transparent";
      const name = hasLabel ? nameOf(solution ?? pose.label) : "self-motion point";
      readout.textContent = `${name}: α = ${real(pose.alpha).toFixed(4)} rad, β = ${real(pose.beta).toFixed(4)} rad`;
      // The headline is fixed wording; the server's note (if any) explains the case.
      const complexSolution = solution ? !solution.real : !pose.assemblable;
      note.hidden = pose.assemblable && !pose.note;
      headline.textContent = pose.assemblable ? "" : (complexSolution ? NOT_ASSEMBLABLE : "not assemblable");
      detail.textContent = pose.note || "";
      root.classList.toggle("not-assemblable", !pose.assemblable);
    },
  };
}

// viser switches to its phone layout (a control sheet over the scene) below 576 px: render the
// iframe at least this wide and scale it down to the panel, so the mechanism stays in view.
const MIN_VIEWPORT = 640;

function fitWideViewport(frame, hook) {
  const box = frame.parentElement;
  const fit = () => {
    const { width, height } = box.getBoundingClientRect();
    if (!width || !height) return;
    const scale = Math.min(1, width / MIN_VIEWPORT);
    hook.scale = scale;
    frame.style.width = `${width / scale}px`;
    frame.style.height = `${height / scale}px`;
    frame.style.transform = scale < 1 ? `scale(${scale})` : "";
  };
  new ResizeObserver(fit).observe(box);
  fit();
}

/** viser's page URL, with the lighter settings when WebGL renders in software. */
function viewerUrl(url) {
  if (!softwareWebGL()) return url;
  const dpr = SOFTWARE_DPR * (window.devicePixelRatio || 1);
  return `${url}${url.includes("?") ? "&" : "?"}fixedDpr=${dpr}&antialias=off&frames=lean`; // see app/viser_bridge.py
}

let software = null;

function softwareWebGL() {
  if (software !== null) return software;
  software = false;
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    const info = gl?.getExtension("WEBGL_debug_renderer_info");
    const renderer = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl?.getParameter(gl.RENDERER);
    software = SOFTWARE_RENDERER.test(String(renderer ?? ""));
    gl?.getExtension("WEBGL_lose_context")?.loseContext();
  } catch { /* no WebGL at all: viser will say so itself */ }
  return software;
}

/** The pose carries real parts; accept [re, im] too. */
function real(value) {
  return Array.isArray(value) ? value[0] : value;
}
