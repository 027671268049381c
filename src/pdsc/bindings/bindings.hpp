// The expose functions of pdsc._native, one per stage of the data flow: each binds the
// C++ of its stage (src/pdsc/<stage>/) and is defined in bindings/<stage>.cpp; module.cpp
// calls them in the order of the stages.
#pragma once

#include <nanobind/nanobind.h>

namespace pdsc {

void bind_model(nanobind::module_& m);    // Friction, FramePositions, JointSpaceDynamics, TaskKinematics
void bind_motion(nanobind::module_& m);   // QuinticHermite, Trajectory, MasterSegment, Reference, coarse_check
void bind_control(nanobind::module_& m);  // LawKind, LawSpec
void bind_sim(nanobind::module_& m);      // NoiseSpec, PerturbationSpec, Integrator, RunSpec, Failure, simulate, Probe

}  // namespace pdsc
