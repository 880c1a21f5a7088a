// Validates glTF files with the Khronos glTF-Validator: an answer about fiat's glTF writer
// that does not come from fiat or the gltf crate. Exits 1 on any error or warning.
const validator = require('gltf-validator');
const fs = require('fs');
const path = require('path');

(async () => {
  let bad = 0;
  for (const file of process.argv.slice(2)) {
    const data = new Uint8Array(fs.readFileSync(file));
    const report = await validator.validateBytes(data, {
      uri: file,
      externalResourceFunction: (uri) =>
        new Promise((resolve, reject) => {
          try {
            resolve(new Uint8Array(fs.readFileSync(path.join(path.dirname(file), decodeURI(uri)))));
          } catch (e) {
            reject(e.toString());
          }
        }),
    });
    const i = report.issues;
    console.log(`${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos`);
    for (const m of i.messages) console.log(`  ${m.severity} ${m.code} ${m.pointer || ''} ${m.message}`);
    bad += i.numErrors + i.numWarnings;
  }
  process.exit(bad > 0 ? 1 : 0);
})();
