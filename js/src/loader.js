// The small module each kinlab live view carries (anywidget's _esm).  The three.js bundle is
// big, so it travels once per kernel, in the state of one shared runtime widget; every view
// imports it from there (once per page, cached by its hash) and hands over to its render().
const CACHE = "__kinlab_live_modules";

function load(model) {
  const cache = (globalThis[CACHE] ??= {});
  const hash = model.get("_bundle_hash");
  cache[hash] ??= (async () => {
    const id = model.get("_runtime").replace(/^IPY_MODEL_/, "");
    const runtime = await model.widget_manager.get_model(id);
    const url = URL.createObjectURL(new Blob([runtime.get("code")], { type: "text/javascript" }));
    try {
      return await import(/* @vite-ignore */ url);
    } finally {
      URL.revokeObjectURL(url);
    }
  })();
  return cache[hash];
}

export default {
  async render({ model, el }) {
    const live = await load(model);
    return live.render({ model, el });
  },
};
