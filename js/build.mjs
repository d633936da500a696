// Build kinlab/notebook/static/{live,loader}.js from src/ (run by `npm run build`; deterministic
// given package-lock.json, so CI rebuilds it and compares bytes with the committed files).
import { build } from "esbuild";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const outdir = process.argv[2] ?? join(here, "..", "kinlab", "notebook", "static");
const common = { bundle: true, format: "esm", minify: true, target: "es2020", legalComments: "eof", logLevel: "warning" };
await build({ ...common, entryPoints: [join(here, "src", "live.js")], outfile: join(outdir, "live.js") });
await build({ ...common, entryPoints: [join(here, "src", "loader.js")], outfile: join(outdir, "loader.js") });
