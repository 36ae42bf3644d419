//! `ocular._native`: the Rust environment, vector environment and plant for
//! Python. Thin: conversion and error mapping only; the physics stays in Rust.

use std::sync::Arc;

mod policy;
use policy::NativePolicy;

use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike1, PyArrayLike2, PyArrayMethods};
use ocular_env::{
    AutoReset, Env, EnvError, EnvState, EyeEnv, FixationConfig, Info, ResetOptions, VecEnv,
};
use ocular_model::Model;
use ocular_sim::{output, step, Data, DataState, Integrator, Paths, SimError};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

create_exception!(
    _native,
    OcularError,
    PyException,
    "Base of every ocular error."
);
create_exception!(
    _native,
    ModelError,
    OcularError,
    "The model file is invalid or unsupported."
);
create_exception!(
    _native,
    ConfigError,
    OcularError,
    "An invalid configuration or reset option."
);
create_exception!(
    _native,
    InvalidActionError,
    OcularError,
    "An action of the wrong length or with NaN/inf."
);
create_exception!(
    _native,
    ResetNeeded,
    OcularError,
    "step() before reset() or after the episode ended."
);
create_exception!(
    _native,
    SimulationError,
    OcularError,
    "The plant could not be integrated."
);

fn env_err(e: EnvError) -> PyErr {
    let msg = e.to_string();
    match e {
        EnvError::ActionLength { .. } | EnvError::NonFiniteAction { .. } => {
            InvalidActionError::new_err(msg)
        }
        EnvError::NeedsReset => ResetNeeded::new_err(msg),
        EnvError::InvalidConfig { .. } => ConfigError::new_err(msg),
        EnvError::Model(_) => ModelError::new_err(msg),
        EnvError::Sim(_) => SimulationError::new_err(msg),
    }
}

/// The Python exception of a plant error, its message after `context`.
fn sim_err(e: &SimError, context: &str) -> PyErr {
    let msg = format!("{context}{e}");
    match e {
        SimError::ExcitationCount { .. }
        | SimError::NonFiniteExcitation { .. }
        | SimError::ExcitationOutOfRange { .. } => InvalidActionError::new_err(msg),
        SimError::InvalidIntegrator(_) => ConfigError::new_err(msg),
        SimError::InvalidPathTable(_)
        | SimError::NonFiniteState { .. }
        | SimError::StateLength { .. }
        | SimError::InvalidStep(_)
        | SimError::NoMuscleEquilibrium { .. }
        | SimError::StepTooSmall { .. } => SimulationError::new_err(msg),
    }
}

/// The model file at `path` (or the embedded paper model) with the
/// clinical `variants` applied in order.
fn load_model(path: Option<&str>, variants: &[String]) -> PyResult<Arc<Model>> {
    let model_err = |e: &dyn std::fmt::Display| ModelError::new_err(e.to_string());
    if !variants.is_empty() {
        let v = ocular_sim::variant::parse_specs(variants)
            .map_err(|e| ConfigError::new_err(e.to_string()))?;
        return ocular_sim::variant::apply_to_file(path.map(std::path::Path::new), &v)
            .map(|e| Arc::new(e.model))
            .map_err(|e| match e {
                ocular_sim::variant::VariantError::Model { .. } => model_err(&e),
                _ => ConfigError::new_err(e.to_string()),
            });
    }
    let m = match path {
        Some(p) => ocular_model::load_osim(std::path::Path::new(p)),
        None => ocular_model::default_model(),
    };
    m.map(Arc::new).map_err(|e| model_err(&e))
}

/// `variant`: a spec string, a list of them, or None.
fn variants_of(v: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    match v {
        None => Ok(Vec::new()),
        Some(v) if v.is_none() => Ok(Vec::new()),
        Some(v) => {
            if let Ok(s) = v.extract::<String>() {
                Ok(vec![s])
            } else {
                v.extract::<Vec<String>>().map_err(|_| {
                    ConfigError::new_err("variant must be a spec string or a list of them")
                })
            }
        }
    }
}

/// The settings a Python caller may give, kept to re-create the environment (pickling).
#[derive(Clone, Debug)]
struct Spec {
    model: Option<String>,
    variants: Vec<String>,
    config: FixationConfig,
}

/// The default integrator at `tolerance`, or the one `spec` names
/// (`"rk4:2-3"`, `"tsit5:1e-4"`, … as `ocular simulate --integrator`).
fn choose_integrator(tolerance: f64, spec: Option<&str>) -> PyResult<Integrator> {
    if !(tolerance > 0.0 && tolerance < 1.0) {
        return Err(ConfigError::new_err("tolerance must be in (0, 1)"));
    }
    match spec {
        None => Ok(Integrator::adaptive(tolerance)),
        Some(_) if tolerance != ocular_sim::DEFAULT_TOLERANCE => Err(ConfigError::new_err(
            "give tolerance (the default integrator's) or integrator, not both",
        )),
        Some(spec) => spec
            .parse()
            .map_err(|e: ocular_sim::SimError| ConfigError::new_err(e.to_string())),
    }
}

/// The settings of Python keyword arguments: `model` (an .osim path) and
/// `tolerance` (of the default integrator, instead of `integrator`) are the
/// binding's own; every other key is a [`FixationConfig`] field in its serde
/// form, missing ones taking Rust's defaults. `None` for `integrator` or
/// `weights` means the default.
fn spec_from_kwargs(
    py: Python<'_>,
    model: Option<String>,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<Spec> {
    let mut tolerance = None;
    let mut variants = Vec::new();
    let mut integrator_given = false;
    let settings = PyDict::new(py);
    if let Some(kw) = kwargs {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            match key.as_str() {
                "tolerance" => tolerance = v.extract()?,
                "variant" => variants = variants_of(Some(&v))?,
                "integrator" | "weights" if v.is_none() => {}
                // serde would take any object by its truth value.
                "normalized_actions" => {
                    let b: bool = v.extract().map_err(|_| {
                        ConfigError::new_err("normalized_actions must be True or False")
                    })?;
                    settings.set_item(k, b)?;
                }
                _ => {
                    integrator_given |= key == "integrator";
                    settings.set_item(k, v)?;
                }
            }
        }
    }
    let mut config: FixationConfig = pythonize::depythonize(&settings)
        .map_err(|e| ConfigError::new_err(format!("invalid settings: {e}")))?;
    if let Some(t) = tolerance {
        if integrator_given {
            return Err(ConfigError::new_err(
                "give tolerance (the default integrator's) or integrator, not both",
            ));
        }
        config.integrator = choose_integrator(t, None)?;
    }
    Ok(Spec {
        model,
        variants,
        config,
    })
}

/// The keyword arguments that re-create the environment of `s`.
fn spec_dict<'py>(py: Python<'py>, s: &Spec) -> PyResult<Bound<'py, PyDict>> {
    let d = pythonize::pythonize(py, &s.config)
        .map_err(|e| ConfigError::new_err(e.to_string()))?
        .downcast_into::<PyDict>()?;
    d.set_item("model", s.model.clone())?;
    d.set_item("variant", s.variants.clone())?;
    Ok(d)
}

fn info_dict<'py>(py: Python<'py>, i: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", i.step)?;
    d.set_item("time", i.time)?;
    d.set_item("target", i.target.to_vec().into_pyarray(py))?;
    d.set_item("distance_m", i.distance_m.to_vec().into_pyarray(py))?;
    d.set_item("deviation_deg", i.deviation_deg.to_vec().into_pyarray(py))?;
    d.set_item("vergence_deg", i.vergence_deg)?;
    d.set_item("torsion_deg", i.torsion_deg.to_vec().into_pyarray(py))?;
    d.set_item("muscle_force_n", i.muscle_force_n.clone().into_pyarray(py))?;
    let t = &i.reward_terms;
    let r = PyDict::new(py);
    r.set_item("right_target", t.right_target)?;
    r.set_item("left_target", t.left_target)?;
    r.set_item("pog_pog", t.pog_pog)?;
    r.set_item("vertical", t.vertical)?;
    r.set_item("crossed", t.crossed)?;
    r.set_item("deviation_deg", t.deviation_deg.to_vec().into_pyarray(py))?;
    r.set_item("vergence_error_deg", t.vergence_error_deg)?;
    r.set_item("effort", t.effort)?;
    r.set_item("total", t.total)?;
    d.set_item("reward_terms", r)?;
    d.set_item("clipped", i.clipped)?;
    d.set_item("clipped_total", i.clipped_total)?;
    d.set_item("obs_clipped", i.obs_clipped)?;
    // Present only on the step a plant failure truncated the episode.
    if let Some(e) = &i.plant_error {
        d.set_item("plant_error", e)?;
    }
    Ok(d)
}

/// Infos of N environments as Gymnasium's vector-info dict: each key holds an
/// array over environments, with a boolean mask under `_key`.
fn stacked_infos<'py>(py: Python<'py>, infos: &[Info]) -> PyResult<Bound<'py, PyDict>> {
    let n = infos.len();
    let d = PyDict::new(py);
    let put = |k: &str, v: Bound<'py, PyAny>| -> PyResult<()> {
        d.set_item(k, v)?;
        d.set_item(format!("_{k}"), vec![true; n].into_pyarray(py))?;
        Ok(())
    };
    let col = |f: &dyn Fn(&Info) -> f64| -> Vec<f64> { infos.iter().map(f).collect() };
    let mat = |w: usize, f: &dyn Fn(&Info) -> Vec<f64>| -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = infos.iter().flat_map(f).collect();
        Ok(flat.into_pyarray(py).reshape([n, w])?.into_any())
    };
    put(
        "step",
        infos
            .iter()
            .map(|i| i.step as u64)
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any(),
    )?;
    put("time", col(&|i| i.time).into_pyarray(py).into_any())?;
    put("target", mat(3, &|i| i.target.to_vec())?)?;
    put("distance_m", mat(2, &|i| i.distance_m.to_vec())?)?;
    put("deviation_deg", mat(2, &|i| i.deviation_deg.to_vec())?)?;
    put(
        "vergence_deg",
        col(&|i| i.vergence_deg).into_pyarray(py).into_any(),
    )?;
    put("torsion_deg", mat(2, &|i| i.torsion_deg.to_vec())?)?;
    let nm = infos.first().map_or(0, |i| i.muscle_force_n.len());
    put("muscle_force_n", mat(nm, &|i| i.muscle_force_n.clone())?)?;
    let r = PyDict::new(py);
    r.set_item(
        "right_target",
        col(&|i| i.reward_terms.right_target).into_pyarray(py),
    )?;
    r.set_item(
        "left_target",
        col(&|i| i.reward_terms.left_target).into_pyarray(py),
    )?;
    r.set_item("pog_pog", col(&|i| i.reward_terms.pog_pog).into_pyarray(py))?;
    r.set_item(
        "vertical",
        col(&|i| i.reward_terms.vertical).into_pyarray(py),
    )?;
    r.set_item("crossed", col(&|i| i.reward_terms.crossed).into_pyarray(py))?;
    r.set_item(
        "deviation_deg",
        mat(2, &|i| i.reward_terms.deviation_deg.to_vec())?,
    )?;
    r.set_item(
        "vergence_error_deg",
        col(&|i| i.reward_terms.vergence_error_deg).into_pyarray(py),
    )?;
    r.set_item("effort", col(&|i| i.reward_terms.effort).into_pyarray(py))?;
    r.set_item("total", col(&|i| i.reward_terms.total).into_pyarray(py))?;
    put("reward_terms", r.into_any())?;
    let counts = |f: &dyn Fn(&Info) -> usize| {
        infos
            .iter()
            .map(|i| f(i) as u64)
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any()
    };
    put("clipped", counts(&|i| i.clipped))?;
    put("clipped_total", counts(&|i| i.clipped_total))?;
    put("obs_clipped", counts(&|i| i.obs_clipped))?;
    if infos.iter().any(|i| i.plant_error.is_some()) {
        let errors: Vec<String> = infos
            .iter()
            .map(|i| i.plant_error.clone().unwrap_or_default())
            .collect();
        let mask: Vec<bool> = infos.iter().map(|i| i.plant_error.is_some()).collect();
        d.set_item("plant_error", errors)?;
        d.set_item("_plant_error", mask.into_pyarray(py))?;
    }
    Ok(d)
}

/// The paper's fixation task on the eye plant (one environment).
#[pyclass(module = "ocular._native")]
struct FixationEnv {
    inner: EyeEnv,
    spec: Spec,
}

#[pymethods]
impl FixationEnv {
    /// The fixation task; keyword arguments as `ocular._native.defaults()`
    /// lists them (Rust's defaults), plus `model` and `tolerance`.
    #[new]
    #[pyo3(signature = (model=None, **kwargs))]
    fn new(
        py: Python<'_>,
        model: Option<String>,
        kwargs: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let spec = spec_from_kwargs(py, model, kwargs)?;
        let m = load_model(spec.model.as_deref(), &spec.variants)?;
        let inner = EyeEnv::new(m, spec.config.clone()).map_err(env_err)?;
        Ok(Self { inner, spec })
    }

    /// The keyword arguments that re-create this environment.
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spec_dict(py, &self.spec)
    }

    #[getter]
    fn observation_low<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.observation_space().low.clone().into_pyarray(py)
    }
    #[getter]
    fn observation_high<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.observation_space().high.clone().into_pyarray(py)
    }
    #[getter]
    fn observation_names(&self) -> Vec<String> {
        self.inner.observation_space().names.clone()
    }
    #[getter]
    fn action_low<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.action_space().low.clone().into_pyarray(py)
    }
    #[getter]
    fn action_high<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.action_space().high.clone().into_pyarray(py)
    }
    #[getter]
    fn action_names(&self) -> Vec<String> {
        self.inner.action_space().names.clone()
    }

    /// Starts an episode: (obs, info). `target` sets (ball_tx, ball_ty, ball_tz);
    /// `offset` sets (dy, dz) from the nominal target.
    #[pyo3(signature = (seed=None, target=None, offset=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        target: Option<(f64, f64, f64)>,
        offset: Option<(f64, f64)>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let opts = ResetOptions {
            target: target.map(|t| [t.0, t.1, t.2]),
            offset: offset.map(|o| [o.0, o.1]),
        };
        let (obs, info) = self.inner.reset(seed, Some(&opts)).map_err(env_err)?;
        Ok((obs.into_pyarray(py), info_dict(py, &info)?))
    }

    /// One control step: (obs, reward, terminated, truncated, info).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyArrayLike1<'py, f32, AllowTypeChange>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let a = action.as_array().to_vec();
        let inner = &mut self.inner;
        let s = py.allow_threads(move || inner.step(&a)).map_err(env_err)?;
        Ok((
            s.obs.into_pyarray(py),
            s.reward,
            s.terminated,
            s.truncated,
            info_dict(py, &s.info)?,
        ))
    }

    /// The model-based fixation controller's action for the current state
    /// and target, in this environment's action space: static optimisation
    /// at a commanded turning speed of gain `gain` (1/s; default 100), the
    /// activation dynamics inverted (docs/control.md).
    #[pyo3(signature = (gain=None))]
    fn fixation_controller<'py>(
        &self,
        py: Python<'py>,
        gain: Option<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let c = ocular_control::FixationController::new(self.inner.model())
            .with_gain(gain.unwrap_or(ocular_control::FixationController::DEFAULT_GAIN))
            .and_then(|c| c.with_control_step(self.inner.env_config().control_step))
            .map_err(|e| ConfigError::new_err(e.to_string()))?;
        let u = c
            .excitations_tracking(
                self.inner.data(),
                self.inner.task().target_at(self.inner.data().time),
                self.inner.task().target_velocity_at(self.inner.data().time),
            )
            .map_err(|e| SimulationError::new_err(format!("fixation controller: {e}")))?;
        let normalized = self.spec.config.normalized_actions;
        let a: Vec<f32> = u
            .iter()
            .map(|&e| {
                if normalized {
                    (2.0 * e - 1.0) as f32
                } else {
                    e as f32
                }
            })
            .collect();
        Ok(a.into_pyarray(py))
    }

    /// Records each episode every `sample_ms` ms from the next reset
    /// (`None`: stop); `sample_ms` must divide the control step.
    #[pyo3(signature = (sample_ms=None))]
    fn record(&mut self, sample_ms: Option<u32>) -> PyResult<()> {
        self.inner.record(sample_ms).map_err(env_err)
    }

    /// The recorded trajectory since the last reset: {column: float64 array},
    /// the columns of `ocular simulate` and `target.x/y/z`.
    fn trajectory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let rows = self.inner.trajectory();
        for (k, name) in self.inner.trajectory_columns().iter().enumerate() {
            let col: Vec<f64> = rows.iter().map(|r| r[k]).collect();
            d.set_item(name, col.into_pyarray(py))?;
        }
        Ok(d)
    }

    /// The current state drawn as an RGB array of shape (height, width, 3), uint8.
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let img = self.inner.render();
        let (h, w) = (img.height as usize, img.width as usize);
        Ok(img.rgb.into_pyarray(py).reshape([h, w, 3])?.into_any())
    }

    /// The full state as plain Python values (for pickling).
    fn export_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.export_state();
        let d = PyDict::new(py);
        d.set_item("time", s.data.time)?;
        d.set_item("state", s.data.state)?;
        d.set_item("excitation", s.data.excitation)?;
        d.set_item("h_last", s.data.h_last)?;
        d.set_item("steps", s.steps)?;
        d.set_item("running", s.running)?;
        d.set_item("task", s.task)?;
        d.set_item("clipped_total", s.clipped_total)?;
        d.set_item("rng_seed", s.rng_seed.to_vec())?;
        d.set_item("rng_stream", s.rng_stream)?;
        d.set_item("rng_word_pos", s.rng_word_pos)?;
        Ok(d)
    }

    /// Restores a state from `export_state`.
    fn import_state(&mut self, d: &Bound<'_, PyDict>) -> PyResult<()> {
        let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            d.get_item(k)?
                .ok_or_else(|| ConfigError::new_err(format!("state lacks '{k}'")))
        };
        // The task's state (its target schedule); "target" in older pickles.
        let task: Vec<f64> = match d.get_item("task")? {
            Some(t) => t.extract()?,
            None => get("target")?.extract()?,
        };
        let seed: Vec<u8> = get("rng_seed")?.extract()?;
        let state = EnvState {
            data: DataState {
                time: get("time")?.extract()?,
                state: get("state")?.extract()?,
                excitation: get("excitation")?.extract()?,
                h_last: get("h_last")?.extract()?,
            },
            steps: get("steps")?.extract()?,
            running: get("running")?.extract()?,
            task,
            clipped_total: get("clipped_total")?.extract()?,
            rng_seed: seed
                .try_into()
                .map_err(|_| ConfigError::new_err("rng_seed needs 32 bytes"))?,
            rng_stream: get("rng_stream")?.extract()?,
            rng_word_pos: get("rng_word_pos")?.extract()?,
        };
        self.inner.import_state(&state).map_err(env_err)
    }
}

/// N fixation environments over one model, stepped in parallel with the GIL
/// released; same-step or next-step autoreset.
#[pyclass(module = "ocular._native")]
struct FixationVecEnv {
    inner: VecEnv,
    spec: Spec,
}

#[pymethods]
impl FixationVecEnv {
    /// `num_envs` fixation environments on `threads` threads (0: all
    /// cores), autoreset `"same_step"` or `"next_step"`; keyword arguments
    /// as [`FixationEnv`]'s.
    #[new]
    #[pyo3(signature = (num_envs, threads=0, autoreset="same_step", model=None, **kwargs))]
    fn new(
        py: Python<'_>,
        num_envs: usize,
        threads: usize,
        autoreset: &str,
        model: Option<String>,
        kwargs: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mode = match autoreset {
            "same_step" => AutoReset::SameStep,
            "next_step" => AutoReset::NextStep,
            other => {
                return Err(ConfigError::new_err(format!(
                    "autoreset must be 'same_step' or 'next_step', got {other:?}"
                )))
            }
        };
        let spec = spec_from_kwargs(py, model, kwargs)?;
        let m = load_model(spec.model.as_deref(), &spec.variants)?;
        let inner = VecEnv::new(m, spec.config.clone(), num_envs, threads)
            .map_err(env_err)?
            .with_autoreset(mode);
        Ok(Self { inner, spec })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    #[getter]
    fn threads(&self) -> usize {
        self.inner.threads()
    }
    /// The keyword arguments that re-create one of these environments.
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spec_dict(py, &self.spec)
    }

    /// Resets all: (obs [N, obs_dim], vector info dict). Env i gets seed + i.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let inner = &mut self.inner;
        let (obs, infos) = py
            .allow_threads(move || inner.reset(seed))
            .map_err(env_err)?;
        let n = self.inner.num_envs();
        let d = obs.len() / n;
        let arr = obs.into_pyarray(py).reshape([n, d])?.into_any();
        Ok((arr, stacked_infos(py, &infos)?))
    }

    /// Steps all: (obs, rewards, terminated, truncated, infos, final_obs) where
    /// final_obs[i] is the last observation of an episode that ended (else None).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyArrayLike2<'py, f32, AllowTypeChange>,
    ) -> PyResult<(
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyDict>,
        Bound<'py, PyList>,
    )> {
        let a = actions.as_array();
        let n = self.inner.num_envs();
        let act_dim = self.inner.action_space().len();
        if a.shape() != [n, act_dim] {
            return Err(InvalidActionError::new_err(format!(
                "actions must have shape ({n}, {act_dim}), got {:?}",
                a.shape()
            )));
        }
        let flat: Vec<f32> = a.iter().copied().collect();
        let inner = &mut self.inner;
        let s = py
            .allow_threads(move || inner.step(&flat))
            .map_err(env_err)?;
        let d = s.obs.len() / n;
        let obs = s.obs.into_pyarray(py).reshape([n, d])?.into_any();
        let infos = stacked_infos(py, &s.infos)?;
        let finals = PyList::empty(py);
        for (f, fi) in s.final_obs.into_iter().zip(s.final_info) {
            match (f, fi) {
                (Some(o), Some(i)) => finals.append((o.into_pyarray(py), info_dict(py, &i)?))?,
                _ => finals.append(py.None())?,
            }
        }
        Ok((
            obs,
            s.rewards.into_pyarray(py).into_any(),
            s.terminated.into_pyarray(py).into_any(),
            s.truncated.into_pyarray(py).into_any(),
            infos,
            finals,
        ))
    }

    /// Samples `policy` on every environment until `num_timesteps` steps
    /// have been taken (steps that only reset an environment do not count),
    /// all in Rust with the GIL released. Next-step autoreset only.
    ///
    /// `obs` [N, obs_dim] is the observation the environments are at (what
    /// the last reset or step returned). Returns a dict of arrays over the S
    /// steps taken: `obs` [S + 1, N, obs_dim] (row S is where the
    /// environments are now), `actions` and `env_actions` [S, N, A],
    /// `logp` [S, N], `dist_inputs` [S, N, 2A], `rewards`, `terminated`,
    /// `truncated` and `reset` (the steps that reset instead) [S, N], and
    /// `timesteps`.
    fn rollout<'py>(
        &mut self,
        py: Python<'py>,
        mut policy: PyRefMut<'py, NativePolicy>,
        obs: PyArrayLike2<'py, f32, AllowTypeChange>,
        num_timesteps: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        if self.inner.autoreset() != AutoReset::NextStep {
            return Err(ConfigError::new_err(
                "rollout needs a vector env in next_step autoreset mode",
            ));
        }
        let n = self.inner.num_envs();
        let od = self.inner.observation_space().len();
        let ad = self.inner.action_space().len();
        if policy.obs_dim() != od || policy.act_dim() != ad {
            return Err(ConfigError::new_err(format!(
                "the policy maps {} observations to {} actions; the environment has {od} and {ad}",
                policy.obs_dim(),
                policy.act_dim()
            )));
        }
        let o = obs.as_array();
        if o.shape() != [n, od] {
            return Err(ConfigError::new_err(format!(
                "obs must have shape ({n}, {od}), got {:?}",
                o.shape()
            )));
        }
        let first: Vec<f32> = o.iter().copied().collect();
        let inner = &mut self.inner;
        let pol: &mut NativePolicy = &mut policy;
        let r = py
            .allow_threads(move || -> Result<Rollout, EnvError> {
                let mut r = Rollout {
                    steps: 0,
                    timesteps: 0,
                    obs: first,
                    actions: Vec::new(),
                    env_actions: Vec::new(),
                    logp: Vec::new(),
                    dist_inputs: Vec::new(),
                    rewards: Vec::new(),
                    terminated: Vec::new(),
                    truncated: Vec::new(),
                    reset: Vec::new(),
                };
                while r.timesteps < num_timesteps {
                    let s0 = r.steps;
                    r.actions.resize((s0 + 1) * n * ad, 0.0);
                    r.env_actions.resize((s0 + 1) * n * ad, 0.0);
                    r.logp.resize((s0 + 1) * n, 0.0);
                    r.dist_inputs.resize((s0 + 1) * n * 2 * ad, 0.0);
                    pol.step_rows(
                        &r.obs[s0 * n * od..],
                        n,
                        &mut r.actions[s0 * n * ad..],
                        &mut r.env_actions[s0 * n * ad..],
                        &mut r.logp[s0 * n..],
                        &mut r.dist_inputs[s0 * n * 2 * ad..],
                    );
                    let s = inner.step(&r.env_actions[s0 * n * ad..])?;
                    r.obs.extend_from_slice(&s.obs);
                    r.rewards.extend_from_slice(&s.rewards);
                    r.terminated.extend_from_slice(&s.terminated);
                    r.truncated.extend_from_slice(&s.truncated);
                    r.timesteps += s.reset.iter().filter(|&&x| !x).count();
                    r.reset.extend_from_slice(&s.reset);
                    r.steps += 1;
                }
                Ok(r)
            })
            .map_err(env_err)?;
        let s = r.steps;
        let d = PyDict::new(py);
        d.set_item("obs", r.obs.into_pyarray(py).reshape([s + 1, n, od])?)?;
        d.set_item("actions", r.actions.into_pyarray(py).reshape([s, n, ad])?)?;
        d.set_item(
            "env_actions",
            r.env_actions.into_pyarray(py).reshape([s, n, ad])?,
        )?;
        d.set_item("logp", r.logp.into_pyarray(py).reshape([s, n])?)?;
        d.set_item(
            "dist_inputs",
            r.dist_inputs.into_pyarray(py).reshape([s, n, 2 * ad])?,
        )?;
        d.set_item("rewards", r.rewards.into_pyarray(py).reshape([s, n])?)?;
        d.set_item("terminated", r.terminated.into_pyarray(py).reshape([s, n])?)?;
        d.set_item("truncated", r.truncated.into_pyarray(py).reshape([s, n])?)?;
        d.set_item("reset", r.reset.into_pyarray(py).reshape([s, n])?)?;
        d.set_item("timesteps", r.timesteps)?;
        Ok(d)
    }
}

/// The arrays of one [`FixationVecEnv::rollout`], row-major.
struct Rollout {
    steps: usize,
    timesteps: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    env_actions: Vec<f32>,
    logp: Vec<f32>,
    dist_inputs: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    reset: Vec<bool>,
}

/// The eye plant alone: forward simulation of excitations, as `ocular simulate`.
#[pyclass(module = "ocular._native")]
struct Plant {
    model: Arc<Model>,
}

#[pymethods]
impl Plant {
    /// The plant of `model` (an .osim path; default the paper's model)
    /// with `variant`: a spec or a list of specs (`"cn6:right"`,
    /// `["recess:rMR:5", "resect:rLR:5"]`; see `ocular model --help`).
    #[new]
    #[pyo3(signature = (model=None, variant=None))]
    fn new(model: Option<String>, variant: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        Ok(Self {
            model: load_model(model.as_deref(), &variants_of(variant)?)?,
        })
    }

    #[getter]
    fn muscle_names(&self) -> Vec<String> {
        self.model.muscles.iter().map(|m| m.name.clone()).collect()
    }

    #[getter]
    fn coordinate_names(&self) -> Vec<String> {
        self.model
            .coordinates
            .iter()
            .filter(|c| c.dof.is_some())
            .map(|c| c.name.clone())
            .collect()
    }

    /// Runs excitations [T, n_muscles] (10 ms rows, model muscle order) from the
    /// default state (with `equilibrate`, elastic-tendon fibres first set to
    /// equilibrium, as OpenSim's `equilibrateMuscles`); returns {column: array
    /// of T + 1 values} with the columns of `ocular simulate`.
    #[pyo3(signature = (excitations, tolerance=ocular_sim::DEFAULT_TOLERANCE, equilibrate=false, paths="exact", integrator=None))]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        excitations: PyArrayLike2<'py, f64, AllowTypeChange>,
        tolerance: f64,
        equilibrate: bool,
        paths: &str,
        integrator: Option<&str>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let integrator = choose_integrator(tolerance, integrator)?;
        let paths: Paths = paths
            .parse()
            .map_err(|e: ocular_sim::SimError| ConfigError::new_err(e.to_string()))?;
        let x = excitations.as_array();
        let nm = self.model.muscles.len();
        if x.ncols() != nm {
            return Err(InvalidActionError::new_err(format!(
                "excitations need {nm} columns, got {}",
                x.ncols()
            )));
        }
        let rows: Vec<Vec<f64>> = x.rows().into_iter().map(|r| r.to_vec()).collect();
        let model = self.model.clone();
        let (h, out) = py.allow_threads(move || -> PyResult<(Vec<String>, Vec<Vec<f64>>)> {
            let mut d = Data::new(&model);
            d.integrator = integrator;
            d.set_paths(&model, paths).map_err(|e| sim_err(&e, ""))?;
            if equilibrate {
                d.equilibrate_muscles(&model).map_err(|e| sim_err(&e, ""))?;
            }
            let mut out = vec![output::row(&model, &mut d)];
            for (k, r) in rows.iter().enumerate() {
                d.set_excitations(&model, r)
                    .map_err(|e| sim_err(&e, &format!("row {k}: ")))?;
                step(&model, &mut d).map_err(|e| sim_err(&e, &format!("step {k}: ")))?;
                out.push(output::row(&model, &mut d));
            }
            Ok((output::columns(&model), out))
        })?;
        let dict = PyDict::new(py);
        for (c, name) in h.iter().enumerate() {
            let col: Vec<f64> = out.iter().map(|r| r[c]).collect();
            dict.set_item(name, col.into_pyarray(py))?;
        }
        Ok(dict)
    }
}

/// The fixation task's settings and their defaults, as keyword arguments.
#[pyfunction]
fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    spec_dict(
        py,
        &Spec {
            model: None,
            variants: Vec::new(),
            config: FixationConfig::default(),
        },
    )
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(defaults, m)?)?;
    m.add_class::<FixationEnv>()?;
    m.add_class::<FixationVecEnv>()?;
    m.add_class::<NativePolicy>()?;
    m.add_class::<Plant>()?;
    let py = m.py();
    m.add("OcularError", py.get_type::<OcularError>())?;
    m.add("ModelError", py.get_type::<ModelError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("InvalidActionError", py.get_type::<InvalidActionError>())?;
    m.add("ResetNeeded", py.get_type::<ResetNeeded>())?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    Ok(())
}
