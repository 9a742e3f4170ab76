//! One command through the whole model: filter (35) -> resolver ->
//! displacements (28) -> motor counts. Built once per configuration; `solve` allocates
//! nothing and runs in bounded time.

use super::coupled::{Coupled, SectionView};
use super::filter::{ClipReason, FilterLimits, InputFilter};
use super::resolve::{ResolveError, Resolver};
use super::{Manipulator, N_MAX, Q, TendonVec};
use crate::config::{AxialStrain, Config, ResolverKind};

/// The model of one design with its chosen resolver.
pub struct Model {
    /// Mechanics (Km, D, Cm, counts).
    pub man: Manipulator,
    /// Input filter (35) of a one-section design; with several sections, the base
    /// section alone (the design's filter is `coupled`).
    pub filter: InputFilter,
    /// The filter of a design of several coupled sections (None: one section).
    pub coupled: Option<Box<Coupled>>,
    /// Tension resolver (D-dagger).
    pub resolver: Resolver,
    /// Pretension floor \[N\].
    pub min_tension: f64,
    /// eps used when a command gives none [-].
    pub default_eps: f64,
}

/// Everything one command resolves to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solution {
    /// The command as given (eps filled in when absent).
    pub q_des: Q,
    /// The filter's output q_clip.
    pub q: Q,
    /// Why q differs from q_des.
    pub reasons: ClipReason,
    /// Tendon tensions \[N\].
    pub tensions: TendonVec,
    /// Largest tension \[N\].
    pub max_tension: f64,
    /// Tendon displacements y \[m\].
    pub displacements: TendonVec,
    /// Motor targets \[counts\].
    pub counts: [i32; N_MAX],
}

impl Solution {
    /// The n motor targets \[counts\].
    pub fn counts(&self) -> &[i32] {
        &self.counts[..self.tensions.len()]
    }
}

impl Model {
    /// Build from a validated configuration; `resolver` overrides `controller.resolver`.
    pub fn from_config(cfg: &Config, resolver: Option<ResolverKind>) -> Result<Model, ResolveError> {
        let man = Manipulator::from_config(cfg);
        let c = &cfg.controller;
        let limits = FilterLimits {
            max_curvature: Some(c.max_curvature),
            min_tension: c.min_tension,
            max_tension: c.max_tension,
        };
        let kmax: Vec<Option<f64>> = cfg.manipulator.sections.iter().map(|s| s.max_curvature).collect();
        Self::with_sections(man, limits, resolver.unwrap_or(c.resolver), c.axial_strain, &kmax)
    }

    /// Build from parts.
    pub fn new(
        man: Manipulator,
        limits: FilterLimits,
        kind: ResolverKind,
        axial_strain: AxialStrain,
    ) -> Result<Model, ResolveError> {
        Self::with_sections(man, limits, kind, axial_strain, &[])
    }

    /// Build from parts, with each section's own curvature limit (`None` or absent:
    /// `limits.max_curvature`).
    pub fn with_sections(
        man: Manipulator,
        limits: FilterLimits,
        kind: ResolverKind,
        axial_strain: AxialStrain,
        kmax: &[Option<f64>],
    ) -> Result<Model, ResolveError> {
        let (filter, coupled) = if man.k > 1 {
            (InputFilter::new(&man.section_alone(0).0, limits), Some(Box::new(Coupled::new(&man, limits, kmax))))
        } else {
            (InputFilter::new(&man, limits), None)
        };
        let resolver = Resolver::new(kind, &man, limits.min_tension)?;
        let default_eps = match axial_strain {
            AxialStrain::Value(e) => e,
            AxialStrain::Auto => filter.auto_eps(limits.max_curvature.unwrap_or(0.0)),
        };
        Ok(Model { man, filter, coupled, resolver, min_tension: limits.min_tension, default_eps })
    }

    /// Each section, base first: the design itself when it has one.
    pub fn sections(&self) -> Vec<SectionView<'_>> {
        match &self.coupled {
            Some(c) => c.sections().collect(),
            None => vec![SectionView {
                man: &self.man,
                filter: &self.filter,
                max_curvature: self.filter.limits().max_curvature,
            }],
        }
    }

    /// Configuration dimension m (2 planar, 3 spatial).
    pub fn m(&self) -> usize {
        self.man.m
    }

    /// q_des from a one-section command: curvature [1/m] (planar uses `kappa[0]`) and eps
    /// (default when absent). With several sections, every section gets it.
    pub fn q_des(&self, kappa: [f64; 2], eps: Option<f64>) -> Q {
        let e = eps.unwrap_or(self.default_eps);
        let one = if self.man.sec_m == 2 { Q::planar(kappa[0], e) } else { Q::spatial(kappa[0], kappa[1], e) };
        let mut q = Q::zeros_sections(self.man.k, self.man.sec_m);
        for j in 0..self.man.k {
            q.set_section(j, &one);
        }
        q
    }

    /// q_des of a command given section by section, base first: each section's curvature
    /// [1/m] and eps (default when absent). Sections past the design's are ignored, missing
    /// ones are straight at the default strain (the parsers give exactly k).
    pub fn q_of_sections(&self, sections: impl IntoIterator<Item = ([f64; 2], Option<f64>)>) -> Q {
        let mut q = self.q_des([0.0, 0.0], None);
        for (j, (kappa, eps)) in sections.into_iter().enumerate().take(self.man.k) {
            let e = eps.unwrap_or(self.default_eps);
            let one = if self.man.sec_m == 2 { Q::planar(kappa[0], e) } else { Q::spatial(kappa[0], kappa[1], e) };
            q.set_section(j, &one);
        }
        q
    }

    /// The input filter (35) alone: q_clip and why it differs from `q` (the design's
    /// filter, one section or coupled, with the resolver's largest tension for the
    /// ceiling). A feasible q is one this leaves unchanged. No allocation.
    pub fn filter_q(&mut self, q: &Q) -> (Q, ClipReason) {
        self.filter_q_seen(q, |_, _| {})
    }

    /// [`Model::filter_q`], telling `seen` each largest tension \[N\] it computes and where.
    pub fn filter_q_seen(&mut self, q: &Q, mut seen: impl FnMut(&Q, f64)) -> (Q, ClipReason) {
        let (man, resolver, lo) = (&self.man, &mut self.resolver, self.min_tension);
        let mut peak = |x: &Q| {
            let v = resolver.peak(man, x, lo);
            seen(x, v);
            v
        };
        let f = match &self.coupled {
            Some(c) => c.filter(q, &mut peak),
            None => self.filter.apply(q, &mut peak),
        };
        (f.q, f.reasons)
    }

    /// Filter, resolve, and map one command to displacements and counts; a non-finite value
    /// on the way or a motor target beyond i32 is an error, never a saturated result.
    pub fn solve(&mut self, q_des: &Q) -> Result<Solution, ResolveError> {
        let (q, reasons) = self.filter_q(q_des);
        if !q.as_slice().iter().all(|x| x.is_finite()) {
            return Err(ResolveError::NotFinite);
        }
        let (man, resolver, lo) = (&self.man, &mut self.resolver, self.min_tension);
        // Built in place: each of its arrays is sized for the largest design, so a copy
        // costs a small design more than its arithmetic.
        let mut s = Solution {
            q_des: *q_des,
            q,
            reasons,
            tensions: TendonVec::zeros(man.n),
            max_tension: 0.0,
            displacements: TendonVec::zeros(man.n),
            counts: [0i32; N_MAX],
        };
        s.max_tension = resolver.resolve_into(man, &s.q, lo, &mut s.tensions)?;
        man.displacements_into(&s.q, &s.tensions, &mut s.displacements);
        if !(s.tensions.iter().chain(s.displacements.iter()).all(|x| x.is_finite()) && s.max_tension.is_finite()) {
            return Err(ResolveError::NotFinite);
        }
        man.counts(&s.displacements, &mut s.counts[..man.n]).map_err(|i| ResolveError::TargetOverflow(i as u8))?;
        Ok(s)
    }

    /// A tendon-space command: displacement targets `y` \[m\] taken as they are, checked by
    /// the model's forward kinematics with slack (no tension above the filter's
    /// `max_tension`) and the drives' range. The solution's q is the model's prediction.
    pub fn solve_displacements(&self, y: &TendonVec) -> Result<Solution, ResolveError> {
        let man = &self.man;
        if y.len() != man.n || !y.iter().all(|v| v.is_finite()) {
            return Err(ResolveError::NotFinite);
        }
        let f = man.forward(y);
        if let Some(hi) = self.filter.limits().max_tension {
            if let Some(i) = f.tensions.iter().position(|&t| t > hi) {
                return Err(ResolveError::OverTension(i as u8));
            }
        }
        let mut counts = [0i32; N_MAX];
        man.counts(y, &mut counts[..man.n]).map_err(|i| ResolveError::TargetOverflow(i as u8))?;
        Ok(Solution {
            q_des: f.q,
            q: f.q,
            reasons: Default::default(),
            tensions: f.tensions,
            max_tension: f.tensions.max(),
            displacements: *y,
            counts,
        })
    }
}
