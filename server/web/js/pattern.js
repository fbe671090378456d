// The cut pattern (pattern.svg) at true scale, with zoom, pan and its layers toggled.

const PX_PER_MM = 96 / 25.4; // CSS pixels per CSS millimetre

/**
 * Puts the pattern's SVG text into `container` and returns its controls. The SVG's own size is
 * in millimetres, so zoom 1 is 1:1 in CSS millimetres. `onZoom(zoom)` hears every change.
 */
export function patternView(container, svgText, onZoom = () => {}) {
  const doc = new DOMParser().parseFromString(svgText, 'image/svg+xml');
  const svg = document.importNode(doc.documentElement, true);
  if (svg.localName !== 'svg') throw new Error('pattern.svg is not an SVG document');
  // The file is the server's own, but nothing from it may run here.
  svg.querySelectorAll('script, foreignObject').forEach((e) => e.remove());
  const widthMm = parseFloat(svg.getAttribute('width'));
  const heightMm = parseFloat(svg.getAttribute('height'));
  container.replaceChildren(svg);
  let zoom = 1;

  function setZoom(next, anchorX = container.clientWidth / 2, anchorY = container.clientHeight / 2) {
    next = Math.min(Math.max(next, 0.01), 200);
    // Keep the point under the anchor where it is.
    const x = (container.scrollLeft + anchorX) / zoom;
    const y = (container.scrollTop + anchorY) / zoom;
    zoom = next;
    svg.setAttribute('width', `${widthMm * zoom}mm`);
    svg.setAttribute('height', `${heightMm * zoom}mm`);
    container.scrollLeft = x * zoom - anchorX;
    container.scrollTop = y * zoom - anchorY;
    onZoom(zoom);
  }

  function fit() {
    const w = container.clientWidth / (widthMm * PX_PER_MM);
    const h = container.clientHeight / (heightMm * PX_PER_MM);
    setZoom(0.95 * Math.min(w, h), 0, 0);
    container.scrollLeft = 0;
    container.scrollTop = 0;
  }

  container.onwheel = (e) => {
    e.preventDefault();
    const box = container.getBoundingClientRect();
    setZoom(zoom * Math.exp(-e.deltaY / 500), e.clientX - box.left, e.clientY - box.top);
  };
  let drag = null;
  container.onpointerdown = (e) => {
    drag = { x: e.clientX, y: e.clientY, left: container.scrollLeft, top: container.scrollTop };
    container.setPointerCapture(e.pointerId);
    container.classList.add('dragging');
  };
  container.onpointermove = (e) => {
    if (!drag) return;
    container.scrollLeft = drag.left - (e.clientX - drag.x);
    container.scrollTop = drag.top - (e.clientY - drag.y);
  };
  container.onpointerup = () => {
    drag = null;
    container.classList.remove('dragging');
  };
  container.onkeydown = (e) => {
    const step = 40;
    const moves = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, -step], ArrowDown: [0, step] };
    if (moves[e.key]) container.scrollBy(...moves[e.key]);
    else if (e.key === '+' || e.key === '=') setZoom(zoom * 1.25);
    else if (e.key === '-') setZoom(zoom / 1.25);
    else return;
    e.preventDefault();
  };
  fit();

  return {
    svg,
    zoomBy: (factor) => setZoom(zoom * factor),
    trueScale: () => setZoom(1),
    fit,
    /** Shows or hides one operation's group: cut, score or engrave. */
    setLayer(name, visible) {
      const group = svg.querySelector(`g#${name}`);
      if (group) group.style.display = visible ? '' : 'none';
    },
  };
}
