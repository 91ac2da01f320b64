// Validate glTF files with the Khronos glTF validator (npm package gltf-validator).
// usage: NODE_PATH=<node_modules> node gltf_validate.js FILE...  -> one JSON report per file on stdout
const fs = require("fs");
const validator = require("gltf-validator");
(async () => {
  const out = [];
  for (const f of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)));
    out.push({ file: f, issues: report.issues, info: report.info });
  }
  process.stdout.write(JSON.stringify(out));
})().catch((e) => { console.error(String(e)); process.exit(1); });
