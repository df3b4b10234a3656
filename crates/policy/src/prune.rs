//! An ONNX model cut down to what one of its outputs needs, on the model's protobuf bytes: the
//! nodes that output depends on (found backwards, the graph being topologically sorted as ONNX
//! requires), the initializers and graph inputs they read, and that output alone. Every other
//! field (opsets, metadata such as the spec hash, attributes) is copied byte for byte, so the
//! kept nodes compute exactly what they did in the whole graph.
//!
//! A graph that opens with the elementwise normalisation `(input − offset) / scale` (a `Sub` and
//! a `Div` by constants) can also start after it ([`split_normalisation`]): the constants are
//! read out, and the normalised value becomes the graph's input.
//!
//! Why: ONNX Runtime runs every node of a session whatever outputs a run asks for and pays for
//! each node in every run, and a policy's tail (two `Slice`, two `ArgMax`, a `Concat`) and its
//! two normalisation nodes cost more per control step than its three dense layers
//! (`cargo bench -p heatflex-policy --bench inference`).

use std::collections::HashSet;

// Field numbers of the ONNX protobuf messages (onnx.proto3, ONNX IR version 3 and later).
const MODEL_GRAPH: u32 = 7;
const GRAPH_NODE: u32 = 1;
const GRAPH_INITIALIZER: u32 = 5;
const GRAPH_INPUT: u32 = 11;
const GRAPH_OUTPUT: u32 = 12;
const GRAPH_VALUE_INFO: u32 = 13;
const NODE_INPUT: u32 = 1;
const NODE_OUTPUT: u32 = 2;
const NODE_OP_TYPE: u32 = 4;
const VALUE_INFO_NAME: u32 = 1;
const TENSOR_DIMS: u32 = 1;
const TENSOR_DATA_TYPE: u32 = 2;
const TENSOR_FLOAT_DATA: u32 = 4;
const TENSOR_NAME: u32 = 8;
const TENSOR_RAW_DATA: u32 = 9;
/// `TensorProto.DataType.FLOAT`.
const FLOAT: u64 = 1;

const WIRE_VARINT: u8 = 0;
const WIRE_I64: u8 = 1;
const WIRE_LEN: u8 = 2;
const WIRE_I32: u8 = 5;

/// One field of a protobuf message: its number, its bytes as they stand (tag included) and its
/// value: the payload of a length-delimited field, the number of the others (a varint, or the
/// little-endian bits of a fixed-width field).
struct Field<'a> {
    number: u32,
    raw: &'a [u8],
    payload: Option<&'a [u8]>,
    scalar: u64,
}

fn varint(bytes: &[u8], pos: &mut usize) -> Result<u64, String> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *bytes.get(*pos).ok_or("truncated varint")?;
        *pos += 1;
        value |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err("varint longer than 10 bytes".into())
}

fn fields(message: &[u8]) -> Result<Vec<Field<'_>>, String> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < message.len() {
        let start = pos;
        let tag = varint(message, &mut pos)?;
        let number = u32::try_from(tag >> 3).map_err(|_| "field number out of range")?;
        let mut fixed = |width: usize| -> Result<u64, String> {
            let bytes = message.get(pos..pos + width).ok_or("truncated field")?;
            pos += width;
            Ok(bytes
                .iter()
                .rev()
                .fold(0u64, |value, b| (value << 8) | u64::from(*b)))
        };
        let (payload, scalar) = match (tag & 7) as u8 {
            WIRE_VARINT => (None, varint(message, &mut pos)?),
            WIRE_I64 => (None, fixed(8)?),
            WIRE_I32 => (None, fixed(4)?),
            WIRE_LEN => {
                let len = usize::try_from(varint(message, &mut pos)?)
                    .map_err(|_| "length out of range")?;
                let end = pos.checked_add(len).ok_or("length out of range")?;
                let payload = message.get(pos..end).ok_or("truncated field")?;
                pos = end;
                (Some(payload), 0)
            }
            other => return Err(format!("unsupported wire type {other} (field {number})")),
        };
        let raw = message.get(start..pos).ok_or("truncated field")?;
        out.push(Field {
            number,
            raw,
            payload,
            scalar,
        });
    }
    Ok(out)
}

/// The strings of the length-delimited fields numbered `number` of a message.
fn strings(message: &[u8], number: u32) -> Result<Vec<&str>, String> {
    fields(message)?
        .into_iter()
        .filter(|f| f.number == number)
        .map(|f| {
            let bytes = f.payload.ok_or("a string field is not length-delimited")?;
            std::str::from_utf8(bytes).map_err(|e| e.to_string())
        })
        .collect()
}

/// The name a value info (`number` = 1) or tensor (`number` = 8) carries.
fn name_of(message: &[u8], number: u32) -> Result<String, String> {
    Ok(strings(message, number)?
        .first()
        .copied()
        .unwrap_or_default()
        .to_owned())
}

fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8 & 0x7f) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn put_message(out: &mut Vec<u8>, number: u32, payload: &[u8]) {
    put_varint(out, (u64::from(number) << 3) | u64::from(WIRE_LEN));
    put_varint(out, payload.len() as u64);
    out.extend_from_slice(payload);
}

/// The model (serialised `ModelProto`) with its graph cut down to what `output` needs.
pub fn prune_to_output(model: &[u8], output: &str) -> Result<Vec<u8>, String> {
    rewrite_graph(model, |graph| prune_graph(graph, output, None))
}

/// The constants of a graph's opening normalisation, one per input column.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalisation {
    pub offset: Vec<f32>,
    pub scale: Vec<f32>,
}

impl Normalisation {
    /// `(raw − offset) / scale` column by column, in float32 as the graph's `Sub` and `Div`
    /// compute it (one IEEE rounding each), so the values are the graph's to the bit.
    pub fn apply(&self, raw: &[f32], out: &mut [f32]) {
        for (((o, r), offset), scale) in out.iter_mut().zip(raw).zip(&self.offset).zip(&self.scale)
        {
            *o = (r - offset) / scale;
        }
    }
}

/// When the graph feeds `input` only to `Sub(input, offset)` and that only to
/// `Div(·, scale)`, both by float constants of `columns` values: the constants, the name of the
/// normalised value, and the model cut down to what `output` needs from that value on (the
/// normalised value its input, shaped as `input` was). `None` when the graph opens otherwise.
pub fn split_normalisation(
    model: &[u8],
    input: &str,
    output: &str,
    columns: usize,
) -> Result<Option<(Normalisation, String, Vec<u8>)>, String> {
    let graph = fields(model)?
        .into_iter()
        .find(|f| f.number == MODEL_GRAPH)
        .and_then(|f| f.payload)
        .ok_or("no graph")?;
    let Some((normalisation, normalised)) = find_normalisation(graph, input, columns)? else {
        return Ok(None);
    };
    let cut = rewrite_graph(model, |graph| {
        prune_graph(graph, output, Some((input, normalised.as_str())))
    })?;
    Ok(Some((normalisation, normalised, cut)))
}

fn rewrite_graph(
    model: &[u8],
    rewrite: impl Fn(&[u8]) -> Result<Vec<u8>, String>,
) -> Result<Vec<u8>, String> {
    let top = fields(model)?;
    let mut out = Vec::with_capacity(model.len());
    let mut graphs = 0;
    for field in &top {
        match (field.number, field.payload) {
            (MODEL_GRAPH, Some(graph)) => {
                graphs += 1;
                put_message(&mut out, MODEL_GRAPH, &rewrite(graph)?);
            }
            _ => out.extend_from_slice(field.raw),
        }
    }
    if graphs != 1 {
        return Err(format!("expected one graph, found {graphs}"));
    }
    Ok(out)
}

/// A node's operator, inputs and outputs.
struct Node<'a> {
    op: &'a str,
    inputs: Vec<&'a str>,
    outputs: Vec<&'a str>,
}

fn nodes(graph: &[u8]) -> Result<Vec<Node<'_>>, String> {
    fields(graph)?
        .into_iter()
        .filter(|f| f.number == GRAPH_NODE)
        .filter_map(|f| f.payload)
        .map(|node| {
            Ok(Node {
                op: strings(node, NODE_OP_TYPE)?
                    .first()
                    .copied()
                    .unwrap_or_default(),
                inputs: strings(node, NODE_INPUT)?,
                outputs: strings(node, NODE_OUTPUT)?,
            })
        })
        .collect()
}

fn find_normalisation(
    graph: &[u8],
    input: &str,
    columns: usize,
) -> Result<Option<(Normalisation, String)>, String> {
    let nodes = nodes(graph)?;
    let Some((offset, centred)) = sole_reader(&nodes, input, "Sub") else {
        return Ok(None);
    };
    let Some((scale, normalised)) = sole_reader(&nodes, centred, "Div") else {
        return Ok(None);
    };
    let (Some(offset), Some(scale)) = (
        float_initializer(graph, offset, columns)?,
        float_initializer(graph, scale, columns)?,
    ) else {
        return Ok(None);
    };
    Ok(Some((
        Normalisation { offset, scale },
        normalised.to_owned(),
    )))
}

/// When `value` is read by one node alone, an `op` taking it as its first of two inputs and
/// making one output: that node's second input and its output.
fn sole_reader<'a>(nodes: &[Node<'a>], value: &str, op: &str) -> Option<(&'a str, &'a str)> {
    let mut readers = nodes.iter().filter(|n| n.inputs.contains(&value));
    let (Some(node), None) = (readers.next(), readers.next()) else {
        return None;
    };
    match (node.op == op, &node.inputs[..], &node.outputs[..]) {
        (true, [first, other], [made]) if *first == value => Some((other, made)),
        _ => None,
    }
}

/// The values of the float initializer `name` when it holds exactly `count` of them in one
/// dimension.
fn float_initializer(graph: &[u8], name: &str, count: usize) -> Result<Option<Vec<f32>>, String> {
    for field in fields(graph)? {
        let (GRAPH_INITIALIZER, Some(tensor)) = (field.number, field.payload) else {
            continue;
        };
        if name_of(tensor, TENSOR_NAME)? != name {
            continue;
        }
        let mut dims = Vec::new();
        let mut data_type = 0;
        let mut values = Vec::new();
        for f in fields(tensor)? {
            match (f.number, f.payload) {
                (TENSOR_DIMS, None) => dims.push(f.scalar),
                (TENSOR_DIMS, Some(packed)) => {
                    let mut pos = 0;
                    while pos < packed.len() {
                        dims.push(varint(packed, &mut pos)?);
                    }
                }
                (TENSOR_DATA_TYPE, None) => data_type = f.scalar,
                (TENSOR_RAW_DATA, Some(raw)) | (TENSOR_FLOAT_DATA, Some(raw)) => values.extend(
                    raw.chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                ),
                (TENSOR_FLOAT_DATA, None) => values.push(f32::from_bits(f.scalar as u32)),
                _ => {}
            }
        }
        let fits = data_type == FLOAT && dims == [count as u64] && values.len() == count;
        return Ok(fits.then_some(values));
    }
    Ok(None)
}

/// The graph cut down to what `output` needs; with `start` = (old input, new input) the graph
/// begins at the new input instead, which takes the old one's type.
fn prune_graph(graph: &[u8], output: &str, start: Option<(&str, &str)>) -> Result<Vec<u8>, String> {
    let all = fields(graph)?;
    if !all.iter().any(|f| {
        f.number == GRAPH_OUTPUT
            && f.payload
                .is_some_and(|p| name_of(p, VALUE_INFO_NAME).is_ok_and(|n| n == output))
    }) {
        return Err(format!("no output `{output}`"));
    }
    // Walk the nodes backwards from the output: a node is kept when it makes a needed value
    // that is not the new input, and its inputs are needed in turn.
    let given = start.map(|(_, new)| new);
    let mut needed: HashSet<String> = HashSet::from([output.to_owned()]);
    let mut kept_nodes = HashSet::new();
    for (index, field) in all.iter().enumerate().rev() {
        if let (GRAPH_NODE, Some(node)) = (field.number, field.payload)
            && strings(node, NODE_OUTPUT)?
                .iter()
                .any(|o| needed.contains(*o) && Some(*o) != given)
        {
            kept_nodes.insert(index);
            needed.extend(strings(node, NODE_INPUT)?.into_iter().map(str::to_owned));
        }
    }
    let mut out = Vec::with_capacity(graph.len());
    for (index, field) in all.iter().enumerate() {
        let keep = match (field.number, field.payload) {
            (GRAPH_NODE, Some(_)) => kept_nodes.contains(&index),
            (GRAPH_INITIALIZER, Some(tensor)) => needed.contains(&name_of(tensor, TENSOR_NAME)?),
            (GRAPH_INPUT, Some(info)) => match start {
                Some((old, new)) if name_of(info, VALUE_INFO_NAME)? == old => {
                    put_message(&mut out, GRAPH_INPUT, &renamed(info, new)?);
                    false
                }
                _ => needed.contains(&name_of(info, VALUE_INFO_NAME)?),
            },
            (GRAPH_VALUE_INFO, Some(info)) => needed.contains(&name_of(info, VALUE_INFO_NAME)?),
            (GRAPH_OUTPUT, Some(info)) => name_of(info, VALUE_INFO_NAME)? == output,
            _ => true,
        };
        if keep {
            out.extend_from_slice(field.raw);
        }
    }
    Ok(out)
}

/// A value info with another name, its type and the rest unchanged.
fn renamed(info: &[u8], name: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(info.len() + name.len());
    put_message(&mut out, VALUE_INFO_NAME, name.as_bytes());
    for field in fields(info)? {
        if field.number != VALUE_INFO_NAME {
            out.extend_from_slice(field.raw);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_round_trip() {
        for value in [0u64, 1, 127, 128, 300, 1 << 35, u64::MAX] {
            let mut bytes = Vec::new();
            put_varint(&mut bytes, value);
            let mut pos = 0;
            assert_eq!(varint(&bytes, &mut pos).unwrap(), value);
            assert_eq!(pos, bytes.len());
        }
    }

    #[test]
    fn truncated_or_foreign_bytes_are_refused() {
        let model = std::fs::read(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/comfort.onnx"),
        )
        .unwrap();
        assert!(prune_to_output(&model[..model.len() / 2], "logits").is_err());
        assert!(prune_to_output(&model, "no_such_output").is_err());
        assert!(prune_to_output(b"\x0f\x01", "logits").is_err());
    }

    /// The shipped graph opens with (observation − obs_offset) / obs_scale: split off, the
    /// constants are the spec's in float32 and the rest of the graph starts at `x0`.
    #[test]
    fn the_normalisation_is_split_off_a_policy_graph() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/comfort.onnx");
        let model = std::fs::read(path).unwrap();
        let (norm, input, cut) = split_normalisation(&model, "observation", "logits", 28)
            .unwrap()
            .unwrap();
        assert_eq!(input, "x0");
        let spec = heatflex_env::spec::PolicySpec::current();
        for (i, o) in spec.observations.iter().enumerate() {
            assert_eq!(norm.offset[i], o.offset as f32, "{}", o.name);
            assert_eq!(norm.scale[i], o.scale as f32, "{}", o.name);
        }
        let graph = fields(&cut)
            .unwrap()
            .into_iter()
            .find(|f| f.number == MODEL_GRAPH)
            .and_then(|f| f.payload)
            .unwrap();
        let ops: Vec<&str> = nodes(graph).unwrap().iter().map(|n| n.op).collect();
        assert_eq!(ops, ["Gemm", "Tanh", "Gemm", "Tanh", "Gemm"]);
        // Another column count, or an input the graph does not open with: no split.
        assert_eq!(
            split_normalisation(&model, "observation", "logits", 27).unwrap(),
            None
        );
        assert_eq!(
            split_normalisation(&model, "x0", "logits", 28).unwrap(),
            None
        );
    }
}
