// report.json (or analysis.json) as tables a person reads: warnings first, then one table per
// section, nested objects as dotted rows (a list of objects, such as refinement.rounds, by index).

const format = (v) => {
  if (typeof v === 'number') {
    if (Number.isInteger(v)) return String(v);
    return Math.abs(v) >= 0.001 && Math.abs(v) < 1e5 ? v.toPrecision(4) : v.toExponential(3);
  }
  if (v === null) return '–';
  if (Array.isArray(v)) return v.map(format).join(', ');
  return String(v);
};

const isObject = (v) => v !== null && typeof v === 'object' && !Array.isArray(v);

/** The rows of a section: [dotted name, value] for every leaf; lists of numbers stay one row. */
export function rows(object, prefix = '', out = []) {
  for (const [key, value] of Object.entries(object)) {
    const name = prefix ? `${prefix}.${key}` : key;
    if (isObject(value)) rows(value, name, out);
    else if (Array.isArray(value) && value.some(isObject)) {
      value.forEach((item, i) =>
        isObject(item) ? rows(item, `${name}.${i}`, out) : out.push([`${name}.${i}`, item]),
      );
    } else out.push([name, value]);
  }
  return out;
}

function table(caption, entries) {
  const t = document.createElement('table');
  t.className = 'table';
  const c = t.createCaption();
  c.textContent = caption.replaceAll('_', ' ');
  const head = t.createTHead().insertRow();
  for (const h of ['figure', 'value']) {
    const th = document.createElement('th');
    th.scope = 'col';
    th.textContent = h;
    head.append(th);
  }
  const body = t.createTBody();
  for (const [name, value] of entries) {
    const tr = body.insertRow();
    const th = document.createElement('th');
    th.scope = 'row';
    th.textContent = name.replaceAll('_', ' ');
    const td = tr.insertCell();
    td.textContent = format(value);
    if (typeof value === 'number') td.className = 'num';
    tr.prepend(th);
  }
  return t;
}

/** Renders `report` into `container`. */
export function showReport(container, report) {
  container.replaceChildren();
  const warnings = report.warnings || [];
  if (warnings.length > 0) {
    const box = document.createElement('div');
    box.className = 'warnings';
    box.setAttribute('role', 'note');
    const h = document.createElement('h4');
    h.textContent = warnings.length === 1 ? 'Warning' : `${warnings.length} warnings`;
    const list = document.createElement('ul');
    for (const w of warnings) {
      const li = document.createElement('li');
      li.textContent = w;
      list.append(li);
    }
    box.append(h, list);
    container.append(box);
  }
  const summary = [];
  const sections = [];
  for (const [key, value] of Object.entries(report)) {
    if (key === 'warnings') continue;
    if (value && typeof value === 'object' && !Array.isArray(value)) sections.push([key, value]);
    else summary.push([key, value]);
  }
  if (summary.length > 0) container.append(table('summary', summary));
  for (const [key, value] of sections) container.append(table(key, rows(value)));
}
