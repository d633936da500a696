// Validate glTF files with the Khronos glTF Validator; prints one JSON report per file.
// usage: node validate.mjs FILE...
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";

const validator = createRequire(import.meta.url)("gltf-validator");
const reports = [];
for (const file of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(await readFile(file)), { maxIssues: 50 });
  reports.push({ file, issues: report.issues });
}
console.log(JSON.stringify(reports));
