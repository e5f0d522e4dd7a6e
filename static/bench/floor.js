// The renderer's floor (benchmarks/bench_browser.py): replay precomputed Plotly.react calls,
// captured from the lab page, into bare plots of the same sizes, timed the way the lab page renders:
// data ready (a task) -> next animation frame: Plotly.react on every plot -> all promises
// resolved -> next animation frame (the one after the paint) = on screen.

const Plotly = window.Plotly;
const now = () => performance.timeOrigin + performance.now();
const nextFrame = () => new Promise((resolve) => requestAnimationFrame(() => resolve(now())));

const plots = {}; // id -> div
let frames = [];  // [{id: [data, layout, config]}]

/** Divs sized like the lab's plots: sizes = {id: [width, height]} (CSS pixels). */
function setup(sizes) {
  const root = document.querySelector("#plots");
  root.replaceChildren();
  for (const [id, [width, height]] of Object.entries(sizes)) {
    const div = document.createElement("div");
    div.id = id;
    div.style.width = `${width}px`;
    div.style.height = `${height}px`;
    root.append(div);
    plots[id] = div;
  }
}

/** capture = {strings: [json...], frames: [{id: [[traceIndex...], layoutIndex, configIndex]}]}:
 *  each distinct JSON text is parsed once, so a trace the lab passed again unchanged (the same
 *  object: Plotly.react skips it) is the same object here too. */
function load(capture) {
  const parsed = capture.strings.map((text) => JSON.parse(text));
  frames = capture.frames.map((frame) => Object.fromEntries(Object.entries(frame).map(
    ([id, [traces, layout, config]]) => [id, [traces.map((i) => parsed[i]), parsed[layout], parsed[config]]])));
  return frames.length;
}

/** Draw frame i on every plot it has (a new trace list, as the lab's panels pass). */
async function draw(i) {
  const frame = frames[i % frames.length];
  const ready = now();
  const start = await nextFrame();
  const plotMs = {}; // the synchronous part of each Plotly.react, per plot
  const drawing = Object.entries(frame).map(([id, [data, layout, config]]) => {
    const t = now();
    const promise = Plotly.react(plots[id], [...data], layout, config);
    plotMs[id] = now() - t;
    return promise;
  });
  await Promise.allSettled(drawing);
  const drawn = now();
  const screen = await nextFrame();
  return { ready, start, drawn, screen, plotMs };
}

window.floor = {
  setup,
  load,
  draw,
  get version() { return Plotly?.version ?? null; },
  get count() { return frames.length; },
};
