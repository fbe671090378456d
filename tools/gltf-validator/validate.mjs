// Validates one glTF/GLB file with the Khronos glTF validator: prints the report as JSON and
// exits 1 if it has any error (2 on a usage or read failure). Usage: node validate.mjs FILE
import { readFile } from 'node:fs/promises';
import validator from 'gltf-validator';

const file = process.argv[2];
if (!file) {
  console.error('usage: node validate.mjs FILE.glb');
  process.exit(2);
}
let bytes;
try {
  bytes = new Uint8Array(await readFile(file));
} catch (err) {
  console.error(`cannot read ${file}: ${err.message}`);
  process.exit(2);
}
const report = await validator.validateBytes(bytes, { maxIssues: 1000 });
console.log(JSON.stringify(report, null, 2));
const { numErrors, numWarnings } = report.issues;
console.error(`${file}: ${numErrors} errors, ${numWarnings} warnings`);
process.exit(numErrors > 0 ? 1 : 0);
