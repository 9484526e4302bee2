// Validate glTF files with the Khronos glTF validator; print one JSON report per file.
// Usage: node js/validate-gltf.mjs FILE.glb|FILE.gltf ...
// External resources (a .gltf's .bin and images) are read from beside the file.
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

async function validate(file) {
  const data = new Uint8Array(await readFile(file));
  const folder = path.dirname(file);
  const report = await validator.validateBytes(data, {
    uri: path.basename(file),
    maxIssues: 0,
    externalResourceFunction: async (uri) =>
      new Uint8Array(await readFile(path.join(folder, decodeURIComponent(uri)))),
  });
  return { file, issues: report.issues, info: report.info };
}

const reports = [];
for (const file of process.argv.slice(2)) {
  reports.push(await validate(file));
}
process.stdout.write(JSON.stringify(reports) + "\n");
