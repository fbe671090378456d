// The submission form: the parameter fields built from the OpenAPI schema of DesignParams
// (defaults, ranges, units, descriptions), field errors next to their field, and the drop zone.

// Fields shown first, in this order; the rest follow alphabetically, nested groups last.
const ORDER = ['triangles_target', 'deployment', 'scale_ratio_max', 'pre_open', 'lattice_rotation_deg',
  'input_units', 'scale', 'orientation'];

function resolve(schema, components) {
  let s = schema;
  for (;;) {
    if (s.$ref) {
      s = { ...components[s.$ref.split('/').pop()], default: s.default ?? components[s.$ref.split('/').pop()].default };
    } else if (s.oneOf) {
      const real = s.oneOf.find((o) => o.type !== 'null');
      s = { ...real, default: s.default ?? real.default, description: s.description ?? real.description };
    } else {
      break;
    }
  }
  const type = Array.isArray(s.type) ? s.type.find((t) => t !== 'null') : s.type;
  return { ...s, type };
}

function unitOf(name) {
  if (name.endsWith('_mm')) return 'mm';
  if (name.endsWith('_deg')) return 'degrees';
  return '';
}

function labelOf(name) {
  const words = name.replace(/_(mm|deg)$/, '').replaceAll('_', ' ');
  const unit = unitOf(name);
  return unit ? `${words} (${unit})` : words;
}

function rangeText(s) {
  if (s.minimum !== undefined && s.maximum !== undefined) return `${s.minimum} to ${s.maximum}`;
  const parts = [];
  if (s.minimum !== undefined) parts.push(`at least ${s.minimum}`);
  if (s.exclusiveMinimum !== undefined) parts.push(`more than ${s.exclusiveMinimum}`);
  if (s.maximum !== undefined) parts.push(`at most ${s.maximum}`);
  if (s.exclusiveMaximum !== undefined) parts.push(`less than ${s.exclusiveMaximum}`);
  return parts.join(' and ');
}

const idOf = (path) => 'param-' + path.replaceAll('.', '-');

/**
 * Builds the fields of `schemaName` into `container`. Returns the form's handle: `values()`
 * (the parameters that differ from their defaults, as the JSON object to send), `reset()`,
 * `showError(path, message)` (false when no field has that path), `clearErrors()` and
 * `invalid()` (the first field the browser finds out of range, after marking it).
 */
export function paramsForm(container, openapi, schemaName = 'DesignParams') {
  const components = openapi.components.schemas;
  const fields = [];
  container.replaceChildren(group(components[schemaName], '', 0));

  function group(schema, prefix, depth) {
    const box = document.createElement('div');
    const names = Object.keys(schema.properties || {});
    const prop = (n) => resolve(schema.properties[n], components);
    names.sort((a, b) => {
      const oa = prop(a).type === 'object', ob = prop(b).type === 'object';
      if (oa !== ob) return oa ? 1 : -1;
      const ia = ORDER.indexOf(a), ib = ORDER.indexOf(b);
      if (ia !== ib) return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib);
      return a.localeCompare(b);
    });
    for (const name of names) {
      const s = prop(name);
      const path = prefix ? `${prefix}.${name}` : name;
      if (s.type === 'object') {
        const details = document.createElement('details');
        const summary = document.createElement('summary');
        summary.textContent = labelOf(name);
        details.append(summary);
        if (s.description) {
          const p = document.createElement('p');
          p.className = 'hint';
          p.textContent = s.description;
          details.append(p);
        }
        details.append(group(s, path, depth + 1));
        box.append(details);
      } else {
        box.append(field(name, path, s));
      }
    }
    return box;
  }

  function field(name, path, s) {
    const row = document.createElement('div');
    row.className = 'field';
    const id = idOf(path);
    const label = document.createElement('label');
    label.htmlFor = id;
    label.textContent = labelOf(name);
    const hint = document.createElement('p');
    hint.className = 'hint';
    hint.id = `${id}-hint`;
    const error = document.createElement('p');
    error.className = 'field-error';
    error.id = `${id}-error`;
    error.setAttribute('aria-live', 'polite');
    const sentence = (text) => (text && !/[.!?]$/.test(text) ? `${text}.` : text);
    const range = rangeText(s);
    const parts = [
      sentence(s.description),
      s.default !== undefined ? `Default ${JSON.stringify(s.default)}${range ? `, ${range}` : ''}.` : sentence(range),
    ];
    hint.textContent = parts.filter(Boolean).join(' ');

    let control;
    let read;
    let write;
    if (s.enum) {
      control = document.createElement('select');
      for (const v of s.enum) control.append(new Option(v, v));
      read = () => control.value;
      write = (v) => { control.value = v; };
    } else if (s.type === 'boolean') {
      control = document.createElement('input');
      control.type = 'checkbox';
      read = () => control.checked;
      write = (v) => { control.checked = Boolean(v); };
    } else if (s.type === 'number' || s.type === 'integer') {
      control = document.createElement('input');
      control.type = 'number';
      control.step = s.type === 'integer' ? '1' : 'any';
      if (s.minimum !== undefined) control.min = s.minimum;
      if (s.maximum !== undefined) control.max = s.maximum;
      read = () => (control.value === '' ? undefined : Number(control.value));
      write = (v) => { control.value = v ?? ''; };
    } else if (s.type === 'array' && s.items?.type !== 'number') {
      // A list of objects (the cones): written as JSON, or the word auto, empty for none.
      // Text that is neither is marked invalid here rather than sent.
      control = document.createElement('textarea');
      control.rows = 2;
      control.placeholder = 'auto, or [{"position_mm": [0, 0, 50], "angle_deg": 300}]';
      const parsed = () => {
        const text = control.value.trim();
        if (text === '') return { value: undefined };
        if (text === 'auto' || text === '"auto"') return { value: 'auto' };
        try {
          const value = JSON.parse(text);
          return Array.isArray(value) ? { value } : { error: 'must be auto or a JSON list' };
        } catch {
          return { error: 'is not valid JSON' };
        }
      };
      control.addEventListener('input', () => control.setCustomValidity(parsed().error ?? ''));
      read = () => parsed().value;
      write = (v) => { control.value = v === undefined ? '' : v === 'auto' ? 'auto' : JSON.stringify(v); };
    } else if (s.type === 'array') {
      // A pair of numbers, [width, height] (the sheet size).
      control = document.createElement('div');
      control.className = 'pair';
      control.setAttribute('role', 'group');
      control.setAttribute('aria-labelledby', `${id}-label`);
      label.id = `${id}-label`;
      label.removeAttribute('for');
      const inputs = ['width', 'height'].map((which, k) => {
        const input = document.createElement('input');
        input.type = 'number';
        input.step = 'any';
        input.id = k === 0 ? id : `${id}-${k}`;
        input.setAttribute('aria-label', `${labelOf(name)}: ${which}`);
        control.append(input);
        return input;
      });
      read = () => inputs.map((i) => Number(i.value));
      write = (v) => inputs.forEach((input, k) => { input.value = v?.[k] ?? ''; });
    } else {
      control = document.createElement('input');
      control.type = /^#[0-9a-f]{6}$/i.test(s.default ?? '') ? 'color' : 'text';
      read = () => control.value;
      write = (v) => { control.value = v ?? ''; };
    }
    if (s.type !== 'array' || control.matches('textarea')) control.id = id;
    control.dataset.path = path;
    for (const el of control.matches('input, select, textarea') ? [control] : control.querySelectorAll('input')) {
      el.setAttribute('aria-describedby', `${hint.id} ${error.id}`);
    }
    write(s.default);
    fields.push({ path, schema: s, control, read, write, error, details: null });
    row.append(label, control, hint, error);
    return row;
  }

  const same = (a, b) => JSON.stringify(a) === JSON.stringify(b);

  return {
    values() {
      const out = {};
      for (const f of fields) {
        const v = f.read();
        if (v === undefined || same(v, f.schema.default)) continue;
        const keys = f.path.split('.');
        let node = out;
        for (const k of keys.slice(0, -1)) node = node[k] ??= {};
        node[keys.at(-1)] = v;
      }
      return out;
    },
    reset() {
      for (const f of fields) f.write(f.schema.default);
      this.clearErrors();
    },
    clearErrors() {
      for (const f of fields) {
        f.error.textContent = '';
        for (const el of f.control.matches('input, select, textarea') ? [f.control] : f.control.querySelectorAll('input')) {
          el.removeAttribute('aria-invalid');
        }
      }
    },
    showError(path, message) {
      const f = fields.find((x) => x.path === path);
      if (!f) return false;
      f.error.textContent = message;
      const first = f.control.matches('input, select, textarea') ? f.control : f.control.querySelector('input');
      first.setAttribute('aria-invalid', 'true');
      for (let d = f.control.closest('details'); d; d = d.parentElement.closest('details')) d.open = true;
      first.focus();
      return true;
    },
    invalid() {
      for (const f of fields) {
        const inputs = f.control.matches('input, select, textarea') ? [f.control] : [...f.control.querySelectorAll('input')];
        const bad = inputs.find((i) => !i.validity.valid);
        if (bad) {
          this.showError(f.path, `${labelOf(f.path.split('.').pop())}: ${bad.validationMessage}`);
          return f.path;
        }
      }
      return null;
    },
  };
}

/** Makes `zone` accept a dropped file for `input`; `onFile(file)` is called for either way in. */
export function dropZone(zone, input, onFile) {
  input.addEventListener('change', () => input.files[0] && onFile(input.files[0]));
  zone.addEventListener('dragover', (e) => {
    e.preventDefault();
    zone.classList.add('over');
  });
  zone.addEventListener('dragleave', () => zone.classList.remove('over'));
  zone.addEventListener('drop', (e) => {
    e.preventDefault();
    zone.classList.remove('over');
    const file = e.dataTransfer.files[0];
    if (file) onFile(file);
  });
}
