// A sequence file checked in the browser before anything is sent, with the
// service's own rules (scene_graph/schema.py: keep the two in step) and the
// chosen model's vocabularies, so that a bad file is named field by field at once.

export class FieldError extends Error {
  constructor(field, message) {
    super(field ? `${field}: ${message}` : message);
    this.field = field;
  }
}

const isId = (v) => Number.isInteger(v) && v >= 0 && v <= 2 ** 31 - 1;
const isLabel = (v) => typeof v === "string" && v.length >= 1 && v.length <= 64;
const show = (v) => {
  const text = JSON.stringify(v);
  return text === undefined ? String(v) : text.length > 40 ? `${text.slice(0, 40)}…` : text;
};

function only(object, allowed, field) {
  for (const k of Object.keys(object)) {
    if (!allowed.includes(k)) {
      throw new FieldError(`${field ? `${field}.` : ""}${k}`, `unknown field (allowed: ${allowed.join(", ")})`);
    }
  }
}

function isObject(v) {
  return v !== null && typeof v === "object" && !Array.isArray(v);
}

// `text` parsed and checked; returns {keyframes, source}; throws FieldError.
export function validateSequence(text, spec) {
  let body;
  try {
    body = JSON.parse(text);
  } catch (error) {
    throw new FieldError(null, `not valid JSON (${error.message})`);
  }
  if (!isObject(body)) throw new FieldError(null, 'expected a JSON object {"keyframes": [...]}');
  only(body, ["keyframes", "source"], "");
  const { keyframes } = body;
  if (keyframes === undefined) throw new FieldError("keyframes", "missing");
  if (!Array.isArray(keyframes)) throw new FieldError("keyframes", `must be a list, got ${show(keyframes)}`);
  if (!keyframes.length) throw new FieldError("keyframes", "must hold at least one keyframe");
  const labels = spec?.object_labels;
  const relations = spec ? [...spec.relations, ...spec.null_relations] : null;
  const needsPositions = Boolean(spec?.node_positions);
  keyframes.forEach((kf, t) => checkKeyframe(kf, `keyframes[${t}]`, labels, relations, needsPositions));
  const { source } = body;
  if (source !== undefined && source !== null) {
    if (!isObject(source)) throw new FieldError("source", `must be an object, got ${show(source)}`);
    only(source, ["dataset", "demo", "split", "action", "group", "keyframe_ids", "segments"], "source");
    if (source.segments != null) checkSegments(source.segments, keyframes.length);
    for (const k of ["dataset", "demo"]) {
      if (!isLabel(source[k])) throw new FieldError(`source.${k}`, `must be a name, got ${show(source[k])}`);
    }
    for (const k of ["split", "action"]) {
      if (source[k] != null && !isLabel(source[k])) throw new FieldError(`source.${k}`, `must be a name, got ${show(source[k])}`);
    }
    const ids = source.keyframe_ids;
    if (ids != null) {
      if (!Array.isArray(ids)) throw new FieldError("source.keyframe_ids", "must be a list");
      ids.forEach((v, i) => {
        if (!isId(v)) throw new FieldError(`source.keyframe_ids[${i}]`, `must be a whole number ≥ 0, got ${show(v)}`);
      });
      if (ids.length !== keyframes.length) {
        throw new FieldError("source.keyframe_ids", `has ${ids.length} ids for ${keyframes.length} keyframes`);
      }
    }
  }
  return { keyframes, source: source ?? null };
}

// A stream's segments: in order, without gap or overlap, covering every keyframe.
function checkSegments(segments, count) {
  if (!Array.isArray(segments) || !segments.length) throw new FieldError("source.segments", "must be a non-empty list");
  let expected = 0;
  segments.forEach((segment, i) => {
    const at = `source.segments[${i}]`;
    if (!isObject(segment)) throw new FieldError(at, `must be an object {"action", "start", "end"}, got ${show(segment)}`);
    only(segment, ["action", "start", "end"], at);
    if (!isLabel(segment.action)) throw new FieldError(`${at}.action`, `must be a name, got ${show(segment.action)}`);
    if (segment.start !== expected) throw new FieldError(`${at}.start`, `is ${show(segment.start)}, expected ${expected} (segments cover every keyframe once, in order)`);
    if (!isId(segment.end) || segment.end <= segment.start || segment.end > count) {
      throw new FieldError(`${at}.end`, `must be after start and at most ${count}, got ${show(segment.end)}`);
    }
    expected = segment.end;
  });
  if (expected !== count) throw new FieldError(`source.segments[${segments.length - 1}].end`, `is ${expected}: keyframes ${expected} to ${count - 1} have no segment`);
}

function checkKeyframe(kf, at, labels, relations, needsPositions) {
  if (!isObject(kf)) throw new FieldError(at, `must be an object {"nodes", "edges"}, got ${show(kf)}`);
  only(kf, ["nodes", "edges"], at);
  const nodes = kf.nodes ?? [];
  const edges = kf.edges ?? [];
  if (!Array.isArray(nodes)) throw new FieldError(`${at}.nodes`, "must be a list");
  if (!Array.isArray(edges)) throw new FieldError(`${at}.edges`, "must be a list");
  const seen = new Set();
  nodes.forEach((node, i) => {
    const f = `${at}.nodes[${i}]`;
    if (!isObject(node)) throw new FieldError(f, `must be an object {"id", "label"}, got ${show(node)}`);
    only(node, ["id", "label", "position"], f);
    if (!isId(node.id)) throw new FieldError(`${f}.id`, `must be a whole number ≥ 0, got ${show(node.id)}`);
    if (seen.has(node.id)) throw new FieldError(`${f}.id`, `duplicate node id ${node.id}`);
    seen.add(node.id);
    if (!isLabel(node.label)) throw new FieldError(`${f}.label`, `must be a class name, got ${show(node.label)}`);
    const p = node.position;
    if (p != null && !(Array.isArray(p) && p.length === 3 && p.every(Number.isFinite))) {
      throw new FieldError(`${f}.position`, `must be [x, y, z], three finite numbers, got ${show(p)}`);
    }
    if (p == null && needsPositions) {
      throw new FieldError(`${f}.position`, "missing: this model reads node positions");
    }
    if (labels && !labels.includes(node.label)) {
      throw new FieldError(`${f}.label`, `unknown object label ${show(node.label)} (the model knows ${labels.join(", ")})`);
    }
  });
  edges.forEach((edge, i) => {
    const f = `${at}.edges[${i}]`;
    if (!isObject(edge)) throw new FieldError(f, `must be an object {"source", "target", "relation"}, got ${show(edge)}`);
    only(edge, ["source", "target", "relation"], f);
    for (const end of ["source", "target"]) {
      if (!isId(edge[end])) throw new FieldError(`${f}.${end}`, `must be a node id, got ${show(edge[end])}`);
      if (!seen.has(edge[end])) throw new FieldError(`${f}.${end}`, `${edge[end]} names no node of this keyframe`);
    }
    if (edge.source === edge.target) throw new FieldError(f, `a self-loop on node ${edge.source}`);
    if (!isLabel(edge.relation)) throw new FieldError(`${f}.relation`, `must be a relation name, got ${show(edge.relation)}`);
    if (relations && !relations.includes(edge.relation)) {
      throw new FieldError(`${f}.relation`, `unknown relation ${show(edge.relation)} (allowed: ${relations.join(", ")})`);
    }
  });
}
