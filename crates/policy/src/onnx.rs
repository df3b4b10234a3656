//! An exported PPO policy run by ONNX Runtime. The graph takes the 28 raw observations
//! (`observation`, float32 [batch, 28]), normalises them inside, and returns the logits
//! (`logits`, [batch, 18]: 7 offsets, then 11 pump levels) and the deterministic action (`action`,
//! int64 [batch, 2]: the argmax of each sub-action).
//!
//! The session runs the graph cut down to the three dense layers ([`crate::prune`]): the
//! normalisation, read out of the graph, is applied here in float32 as the graph's `Sub` and
//! `Div` do, and each head's argmax is taken here as ONNX's `ArgMax` takes it (the first of
//! equal maxima). ONNX Runtime pays for every node in every run, and those five nodes cost more
//! per control step than the network; the logits are the whole graph's to the bit and the
//! actions its own `action` (tested against the whole graph and Stable-Baselines3). A graph
//! that does not open with that normalisation is run from its raw input.

use std::path::Path;

use heatflex_env::action::{Action, OFFSET_CHOICES, PUMP_CHOICES};
use heatflex_env::observation::Observation;
use heatflex_env::spec::PolicySpec;
use heatflex_env::{BatchController, Controller, ControllerError};
use ort::memory::Allocator;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::{Tensor, TensorElementType, TensorRef, ValueType};

use crate::PolicyError;
use crate::{prune, runtime};

/// Metadata key under which the exporter stores the spec hash in the ONNX model.
pub const SPEC_HASH_KEY: &str = "heatflex_spec_hash";
const INPUT: &str = "observation";
const LOGITS: &str = "logits";
const OBSERVATIONS: i64 = 28;
/// Logits of the offset head, then of the pump head.
const OFFSETS: usize = OFFSET_CHOICES as usize;
const ACTIONS: usize = OFFSETS + PUMP_CHOICES as usize;

/// A loaded policy.
pub struct OnnxPolicy {
    name: String,
    session: Session,
    entry: Entry,
    single: SingleRow,
    /// The rows of the last batch as they entered the session, kept for the next one.
    staged_rows: Vec<[f32; 28]>,
}

/// How raw observations enter the session: normalised here when the normalisation was split off
/// the graph, else as they are.
struct Entry {
    input: String,
    normalisation: Option<prune::Normalisation>,
}

impl Entry {
    fn fill(&self, raw: &[f32; 28], out: &mut [f32]) {
        match &self.normalisation {
            Some(n) => n.apply(raw, out),
            None => out.copy_from_slice(raw),
        }
    }
}

/// The tensors of one control step, allocated once per session: the observation row is copied
/// into `input` and ONNX Runtime writes the logits into the tensor preallocated in `options`,
/// so a step allocates no tensors (measured: about a quarter less time per call than tensors
/// made for each run, `cargo bench -p heatflex-policy --bench inference`).
struct SingleRow {
    input: Tensor<f32>,
    options: RunOptions<HasSelectedOutputs>,
}

impl SingleRow {
    fn new() -> Result<Self, ort::Error> {
        let allocator = Allocator::default();
        let options = RunOptions::new()?.with_outputs(
            OutputSelector::no_default()
                .with(LOGITS)
                .preallocate(LOGITS, Tensor::<f32>::new(&allocator, [1usize, ACTIONS])?),
        );
        Ok(Self {
            input: Tensor::<f32>::new(&allocator, [1usize, OBSERVATIONS as usize])?,
            options,
        })
    }
}

impl std::fmt::Debug for OnnxPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxPolicy")
            .field("name", &self.name)
            .finish()
    }
}

fn graph(policy: &str, problem: impl Into<String>) -> PolicyError {
    PolicyError::Graph {
        policy: policy.into(),
        problem: problem.into(),
    }
}

impl OnnxPolicy {
    /// Loads a policy file and checks it: the spec hash in its metadata must be this
    /// environment's, the input float32 [batch, 28], the output `logits` float32 [batch, 18].
    pub fn load(name: &str, path: &Path) -> Result<Self, PolicyError> {
        let env = runtime::environment()?;
        let ort_err = |e: ort::Error| graph(name, format!("{}: {e}", path.display()));
        let model =
            std::fs::read(path).map_err(|e| graph(name, format!("{}: {e}", path.display())))?;
        let file_err = |e: String| graph(name, format!("{}: {e}", path.display()));
        let (entry, network) =
            match prune::split_normalisation(&model, INPUT, LOGITS, OBSERVATIONS as usize)
                .map_err(file_err)?
            {
                Some((normalisation, input, network)) => (
                    Entry {
                        input,
                        normalisation: Some(normalisation),
                    },
                    network,
                ),
                None => (
                    Entry {
                        input: INPUT.into(),
                        normalisation: None,
                    },
                    prune::prune_to_output(&model, LOGITS).map_err(file_err)?,
                ),
            };
        let session = Session::builder(env)
            .map_err(ort_err)?
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| graph(name, e.to_string()))?
            .with_intra_threads(1)
            .map_err(|e| graph(name, e.to_string()))?
            .commit_from_memory(&network)
            .map_err(ort_err)?;
        let expected = PolicySpec::current().hash();
        let found = session
            .metadata()
            .ok()
            .and_then(|m| m.custom(SPEC_HASH_KEY))
            .unwrap_or_else(|| "(none)".into());
        if found != expected {
            return Err(PolicyError::SpecMismatch {
                policy: name.into(),
                expected,
                found,
            });
        }
        let inputs = session.inputs();
        if inputs.len() != 1 || inputs[0].name() != entry.input {
            return Err(graph(
                name,
                format!(
                    "expected one input `{}`, found {:?}",
                    entry.input,
                    inputs.iter().map(|i| i.name()).collect::<Vec<_>>()
                ),
            ));
        }
        match inputs[0].dtype() {
            ValueType::Tensor { ty, shape, .. }
                if *ty == TensorElementType::Float32
                    && shape.len() == 2
                    && shape[1] == OBSERVATIONS => {}
            other => {
                return Err(graph(
                    name,
                    format!(
                        "input `{INPUT}` must be float32 [batch, {OBSERVATIONS}], is {other:?}"
                    ),
                ));
            }
        }
        match session
            .outputs()
            .iter()
            .find(|o| o.name() == LOGITS)
            .map(|o| o.dtype())
        {
            Some(ValueType::Tensor { ty, shape, .. })
                if *ty == TensorElementType::Float32
                    && shape.len() == 2
                    && shape[1] == ACTIONS as i64 => {}
            other => {
                return Err(graph(
                    name,
                    format!("output `{LOGITS}` must be float32 [batch, {ACTIONS}], is {other:?}"),
                ));
            }
        }
        let single = SingleRow::new().map_err(|e| graph(name, e.to_string()))?;
        Ok(Self {
            name: name.into(),
            session,
            entry,
            single,
            staged_rows: Vec::new(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    fn inference_error(&self, e: impl std::fmt::Display) -> PolicyError {
        PolicyError::Inference {
            policy: self.name.clone(),
            reason: e.to_string(),
        }
    }

    /// Runs the graph on a batch of raw observations and hands one output to `read`; the rows
    /// are staged (normalised) in a buffer kept from batch to batch.
    fn with_output<T: ort::value::PrimitiveTensorElementType + Copy + std::fmt::Debug, R>(
        &mut self,
        rows: impl IntoIterator<Item = [f32; 28]>,
        output: &str,
        read: impl FnOnce(&[T]) -> R,
    ) -> Result<R, PolicyError> {
        let mut staged = std::mem::take(&mut self.staged_rows);
        staged.clear();
        staged.extend(rows.into_iter().map(|raw| {
            let mut row = [0.0; 28];
            self.entry.fill(&raw, &mut row);
            row
        }));
        let result = self.run_staged(&staged, output, read);
        self.staged_rows = staged;
        result
    }

    fn run_staged<T: ort::value::PrimitiveTensorElementType + Copy + std::fmt::Debug, R>(
        &mut self,
        rows: &[[f32; 28]],
        output: &str,
        read: impl FnOnce(&[T]) -> R,
    ) -> Result<R, PolicyError> {
        let flat: &[f32] = rows.as_flattened();
        let tensor = TensorRef::from_array_view(([rows.len(), 28], flat))
            .map_err(|e| self.inference_error(e))?;
        let name = self.name.clone();
        let fail = |e: ort::Error| PolicyError::Inference {
            policy: name.clone(),
            reason: e.to_string(),
        };
        let outputs = self
            .session
            .run(ort::inputs![self.entry.input.as_str() => tensor])
            .map_err(fail)?;
        let (_, data) = outputs[output].try_extract_tensor::<T>().map_err(fail)?;
        Ok(read(data))
    }

    /// Runs the graph on a batch of raw observations and copies out one output.
    fn run_batch<T: ort::value::PrimitiveTensorElementType + Copy + std::fmt::Debug>(
        &mut self,
        rows: &[[f32; 28]],
        output: &str,
    ) -> Result<Vec<T>, PolicyError> {
        self.with_output(rows.iter().copied(), output, <[T]>::to_vec)
    }

    /// Deterministic actions (offset index, pump index) for a batch of raw observations.
    pub fn actions(&mut self, rows: &[[f32; 28]]) -> Result<Vec<(i64, i64)>, PolicyError> {
        let logits = self.run_batch::<f32>(rows, LOGITS)?;
        logits
            .chunks_exact(ACTIONS)
            .map(|row| head_argmaxes(row).map_err(|e| self.inference_error(e)))
            .collect()
    }

    /// The deterministic action (offset index, pump index) for one raw observation, through the
    /// preallocated tensors of a single control step.
    pub fn action(&mut self, row: &[f32; 28]) -> Result<(i64, i64), PolicyError> {
        let fail = |reason: String| PolicyError::Inference {
            policy: self.name.clone(),
            reason,
        };
        self.entry
            .fill(row, self.single.input.extract_tensor_mut().1);
        let outputs = self
            .session
            .run_with_options(
                ort::inputs![self.entry.input.as_str() => &self.single.input],
                &self.single.options,
            )
            .map_err(|e| fail(e.to_string()))?;
        match outputs[LOGITS].try_extract_tensor::<f32>() {
            Ok((_, logits)) => head_argmaxes(logits).map_err(fail),
            Err(e) => Err(fail(e.to_string())),
        }
    }

    /// Logits for a batch of raw observations ([batch × 18], offset then pump).
    pub fn logits(&mut self, rows: &[[f32; 28]]) -> Result<Vec<f32>, PolicyError> {
        self.run_batch::<f32>(rows, LOGITS)
    }
}

/// The deterministic action of one row of logits: each head's argmax, the first of equal maxima
/// (ONNX `ArgMax` with its default `select_last_index` = 0). A NaN logit is refused rather than
/// read as some action.
fn head_argmaxes(logits: &[f32]) -> Result<(i64, i64), String> {
    if logits.len() != ACTIONS {
        return Err(format!(
            "output `{LOGITS}` has {} values per row, expected {ACTIONS}",
            logits.len()
        ));
    }
    let argmax = |head: &[f32]| {
        let mut best = 0;
        for (i, value) in head.iter().enumerate() {
            if value.is_nan() {
                return Err(format!("output `{LOGITS}` holds NaN"));
            }
            if *value > head[best] {
                best = i;
            }
        }
        Ok(best as i64)
    };
    Ok((argmax(&logits[..OFFSETS])?, argmax(&logits[OFFSETS..])?))
}

impl BatchController for OnnxPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    /// One call of the network for all runs; the rows' buffer is kept from call to call.
    fn act_batch(
        &mut self,
        observations: &[Observation],
        actions: &mut Vec<Action>,
    ) -> Result<(), ControllerError> {
        let rows = observations.iter().map(Observation::to_array);
        let read = self.with_output::<f32, _>(rows, LOGITS, |logits| {
            actions.clear();
            logits.chunks_exact(ACTIONS).try_for_each(|row| {
                let (offset, pump) = head_argmaxes(row)?;
                actions.push(Action::new(offset, pump).map_err(|e| e.to_string())?);
                Ok::<_, String>(())
            })
        });
        match read {
            Ok(Ok(())) => Ok(()),
            Ok(Err(reason)) => Err(ControllerError {
                controller: self.name.clone(),
                reason,
            }),
            Err(e) => Err(ControllerError {
                controller: self.name.clone(),
                reason: e.to_string(),
            }),
        }
    }

    fn memoryless(&self) -> bool {
        true
    }
}

impl Controller for OnnxPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&mut self, observation: &Observation) -> Result<Action, ControllerError> {
        let fail = |reason: String, name: &str| ControllerError {
            controller: name.to_owned(),
            reason,
        };
        let (offset, pump) = self
            .action(&observation.to_array())
            .map_err(|e| fail(e.to_string(), &self.name))?;
        Action::new(offset, pump).map_err(|e| fail(e.to_string(), &self.name))
    }

    /// The network maps one observation to its action (the argmax of each head).
    fn memoryless(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_head_takes_its_first_maximum_and_nan_is_refused() {
        let mut logits = [0.0f32; ACTIONS];
        logits[2] = 1.5;
        logits[5] = 1.5;
        logits[OFFSETS + 10] = -0.5;
        logits[OFFSETS..].iter_mut().for_each(|v| *v -= 1.0);
        logits[OFFSETS + 10] = 3.0;
        assert_eq!(head_argmaxes(&logits), Ok((2, 10)));
        assert_eq!(head_argmaxes(&[0.0; ACTIONS]), Ok((0, 0)));
        logits[OFFSETS + 3] = f32::NAN;
        assert!(head_argmaxes(&logits).unwrap_err().contains("NaN"));
        assert!(head_argmaxes(&logits[1..]).unwrap_err().contains("18"));
    }
}
