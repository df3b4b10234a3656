//! An ONNX model cut down to what one of its outputs needs, on the model's protobuf bytes: the
//! nodes that output depends on (found backwards, the graph being topologically sorted as ONNX
//! requires), the initializers and graph inputs they read, and that output alone. Every other
//! field (opsets, metadata such as the spec hash, attributes) is copied byte for byte, so the
//! kept nodes compute exactly what they did in the whole graph.
//!
//! Why: ONNX Runtime runs every node of a session whatever outputs a run asks for, and a policy's
//! tail (two `Slice`, two `ArgMax`, a `Concat`) cost more per control step than its three dense
//! layers (`cargo bench -p heatflex-policy --bench inference`).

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
const VALUE_INFO_NAME: u32 = 1;
const TENSOR_NAME: u32 = 8;

const WIRE_VARINT: u8 = 0;
const WIRE_I64: u8 = 1;
const WIRE_LEN: u8 = 2;
const WIRE_I32: u8 = 5;

/// One field of a protobuf message: its number, its bytes as they stand (tag included) and, for
/// a length-delimited field, its payload.
struct Field<'a> {
    number: u32,
    raw: &'a [u8],
    payload: Option<&'a [u8]>,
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
        let payload = match (tag & 7) as u8 {
            WIRE_VARINT => {
                varint(message, &mut pos)?;
                None
            }
            WIRE_I64 => {
                pos += 8;
                None
            }
            WIRE_I32 => {
                pos += 4;
                None
            }
            WIRE_LEN => {
                let len = usize::try_from(varint(message, &mut pos)?)
                    .map_err(|_| "length out of range")?;
                let end = pos.checked_add(len).ok_or("length out of range")?;
                let payload = message.get(pos..end).ok_or("truncated field")?;
                pos = end;
                Some(payload)
            }
            other => return Err(format!("unsupported wire type {other} (field {number})")),
        };
        let raw = message.get(start..pos).ok_or("truncated field")?;
        out.push(Field {
            number,
            raw,
            payload,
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
    let top = fields(model)?;
    let mut out = Vec::with_capacity(model.len());
    let mut graphs = 0;
    for field in &top {
        match (field.number, field.payload) {
            (MODEL_GRAPH, Some(graph)) => {
                graphs += 1;
                put_message(&mut out, MODEL_GRAPH, &prune_graph(graph, output)?);
            }
            _ => out.extend_from_slice(field.raw),
        }
    }
    if graphs != 1 {
        return Err(format!("expected one graph, found {graphs}"));
    }
    Ok(out)
}

fn prune_graph(graph: &[u8], output: &str) -> Result<Vec<u8>, String> {
    let all = fields(graph)?;
    if !all.iter().any(|f| {
        f.number == GRAPH_OUTPUT
            && f.payload
                .is_some_and(|p| name_of(p, VALUE_INFO_NAME).is_ok_and(|n| n == output))
    }) {
        return Err(format!("no output `{output}`"));
    }
    // Walk the nodes backwards from the output: a node is kept when it makes a needed value,
    // and its inputs are needed in turn.
    let mut needed: HashSet<String> = HashSet::from([output.to_owned()]);
    let mut kept_nodes = HashSet::new();
    for (index, field) in all.iter().enumerate().rev() {
        if let (GRAPH_NODE, Some(node)) = (field.number, field.payload)
            && strings(node, NODE_OUTPUT)?
                .iter()
                .any(|o| needed.contains(*o))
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
            (GRAPH_INPUT | GRAPH_VALUE_INFO, Some(info)) => {
                needed.contains(&name_of(info, VALUE_INFO_NAME)?)
            }
            (GRAPH_OUTPUT, Some(info)) => name_of(info, VALUE_INFO_NAME)? == output,
            _ => true,
        };
        if keep {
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
}
