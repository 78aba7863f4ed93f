"""The arm stepped by MuJoCo: an engines.Plant on the MJCF of mjcf.py (or a user's file). No ROS.

One control period holds the saturated effort (the motors' `ctrl`) over `substeps_of` MuJoCo
steps of its RK4 integrator; the disturbance d(t) enters as `qfrc_applied`, sampled at the
start of each MuJoCo step. End stops are the model's joint limits; a hit is counted as the
native plant counts it, when a joint reaches a stop from strictly inside (after each MuJoCo
step). A state carries MuJoCo's whole integration state, so a step never changes the state it
starts from and the simulator can hold the last faithful one; a model rebuilt by a live change
(one more or fewer motor, another mass) goes on from the state's q and qd. Joints of the model
that are not the simulator's (the carriage) start where their joint equality constraint puts
them.
"""
from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from . import mjcf, plant
from .sim_schema import step_of

SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
#: Joint kinds the simulator's joints must have: theta1 a hinge, l_c2 and l_c3 slides.
KINDS = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_SLIDE)
#: Parameters a model file holds instead of the node (live changes of them are refused).
MODEL_VALUES = ('plant.m', 'plant.J', 'plant.m_scale', 'plant.J_scale', 'limits.q_min',
                'limits.q_max')
_UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
             mujoco.mjtWarning.mjWARN_BADQVEL)
#: The last MuJoCo warning. Without a handler MuJoCo writes each into a MUJOCO_LOG.TXT in the
#: working directory; the one that matters here (an unstable step) becomes the simulator's fault.
last_warning = ['']
mujoco.set_mju_user_warning(lambda text: last_warning.__setitem__(0, ' '.join(text.split())))


@dataclass(frozen=True)
class MujocoState:
    """q, qd, t, endstop_hits as plant.PlantState, and MuJoCo's integration state of `model`
    (the compiled model it belongs to: a rebuilt model starts from q and qd instead)."""

    q: np.ndarray
    qd: np.ndarray
    t: float
    endstop_hits: np.ndarray
    physics: np.ndarray
    model: object = field(default=None, compare=False, repr=False)


def _one_line(exc: Exception) -> str:
    return ' '.join(str(exc).split())


class MujocoPlant:
    """One compiled MuJoCo model of the arm and the data it steps in (engines.Plant)."""

    name = 'mujoco'

    def __init__(self, model: mujoco.MjModel, config: plant.PlantConfig, values: dict,
                 path: str, text: str):
        self.model, self.config, self.values = model, config, dict(values)
        self.path = path        # the model file, '' when generated from the parameters
        self.mjcf = text        # the MJCF the model was compiled from
        self.substeps = mjcf.substeps_of(values)
        model.opt.timestep = step_of(values) / self.substeps
        self.data = mujoco.MjData(model)
        where = path or 'the generated model'
        ids = []
        for i, name in enumerate(values['joints']):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                names = [model.joint(k).name for k in range(model.njnt)]
                raise ValueError(f"mujoco.model {where}: no joint named {name!r} (joints "
                                 f"{', '.join(values['joints'])}; the model has "
                                 f"{', '.join(names) or 'none'})")
            if model.jnt_type[jid] != KINDS[i]:
                kind = 'hinge' if KINDS[i] == mujoco.mjtJoint.mjJNT_HINGE else 'slide'
                raise ValueError(f'mujoco.model {where}: joint {name!r} must be a {kind} '
                                 f'(joint {i + 1} of the arm)')
            ids.append(jid)
        self._qadr = model.jnt_qposadr[ids].copy()
        self._dadr = model.jnt_dofadr[ids].copy()
        # (joint index, actuator, gear) per actuated joint; a joint without one is passive
        # (effort 0, as an effort limit of 0 makes it: MuJoCo has no empty control range).
        self._motors = []
        for j, (name, jid) in enumerate(zip(values['joints'], ids)):
            acts = [a for a in range(model.nu) if model.actuator_trntype[a]
                    == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[a, 0] == jid]
            if len(acts) > 1:
                raise ValueError(f'mujoco.model {where}: joint {name!r} has {len(acts)} '
                                 'actuators; the simulator applies its effort through one')
            if acts:
                gear = float(model.actuator_gear[acts[0], 0])
                if gear == 0.0:
                    raise ValueError(f'mujoco.model {where}: the actuator of joint {name!r} '
                                     'has gear 0')
                self._motors.append((j, acts[0], gear))
        self._check_effort(values['limits.effort'])
        self._limited = [(j, int(self._qadr[j]), float(model.jnt_range[jid, 0]),
                          float(model.jnt_range[jid, 1]))
                         for j, jid in enumerate(ids) if model.jnt_limited[jid]]
        # Joint equality constraints y = y0 + poly(x - x0): where the coupled joints start.
        self._couplings = [
            (model.jnt_qposadr[e1], model.jnt_dofadr[e1], model.jnt_qposadr[e2],
             model.jnt_dofadr[e2], model.eq_data[k, :5].copy())
            for k, (e1, e2) in enumerate(zip(model.eq_obj1id, model.eq_obj2id))
            if model.eq_type[k] == mujoco.mjtEq.mjEQ_JOINT and e2 >= 0 and e1 not in ids]

    def _check_effort(self, limits):
        """A model file's motor cannot give more than its control range: an effort limit beyond
        it would be accepted and silently clipped there (the generated model has the limits)."""
        if not self.path:
            return
        for j, act, gear in self._motors:
            if not self.model.actuator_ctrllimited[act]:
                continue
            lo, hi = self.model.actuator_ctrlrange[act]
            most = min(abs(lo), abs(hi)) * abs(gear)
            if float(limits[j]) > most * (1 + 1e-12):
                name = self.values['joints'][j]
                raise ValueError(f'limits.effort {float(limits[j]):g} of joint {name!r}: the '
                                 f'model file {self.path} lets its motor give {most:g} at most '
                                 '(ctrlrange x gear); edit the file and restart the simulator, '
                                 'or stay within it')

    @classmethod
    def build(cls, values: dict, config: plant.PlantConfig) -> 'MujocoPlant':
        """The plant of a parameter set: its `mujoco.model` file, or the generated MJCF."""
        path = values['mujoco.model']
        if not path:
            text = mjcf.mjcf_text(values)
            try:
                return cls(mujoco.MjModel.from_xml_string(text), config, values, '', text)
            except ValueError as exc:
                raise ValueError(f'MuJoCo refuses the generated model: {_one_line(exc)}') from None
        if not os.path.isfile(path):
            raise ValueError(f'mujoco.model: no such file {path!r}')
        try:
            with open(path) as f:
                text = f.read()
            model = mujoco.MjModel.from_xml_path(path)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f'mujoco.model {path}: {_one_line(exc)}') from None
        return cls(model, config, values, path, text)

    def updated(self, values: dict, config: plant.PlantConfig) -> 'MujocoPlant':
        """The plant for a new parameter set: the same model when its MJCF is unchanged, a
        rebuilt one when it changed; a model file cannot follow parameter changes (refused)."""
        if self.path:
            changed = [n for n in MODEL_VALUES if list(values[n]) != list(self.values[n])]
            if changed:
                raise ValueError(f"{', '.join(changed)}: the simulated arm is the model file "
                                 f'{self.path} (mujoco.model); edit the file and restart the '
                                 'simulator')
            self._check_effort(values['limits.effort'])
            if mjcf.substeps_of(values) == self.substeps:
                return self._with(config, values)
            return MujocoPlant(copy.copy(self.model), config, values, self.path, self.mjcf)
        if mjcf.mjcf_text(values) == self.mjcf:
            return self._with(config, values)
        return MujocoPlant.build(values, config)

    def _with(self, config, values) -> 'MujocoPlant':
        """This model and data with another configuration (effort limit, disturbance)."""
        other = copy.copy(self)
        other.config, other.values = config, dict(values)
        return other

    # -------------------------------------------------------------- stepping
    def initial(self, q0, qd0) -> MujocoState:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q0
        d.qvel[self._dadr] = qd0
        for qy, vy, qx, vx, c in self._couplings:
            x = d.qpos[qx] - m.qpos0[qx]
            d.qpos[qy] = m.qpos0[qy] + c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * c[4])))
            d.qvel[vy] = d.qvel[vx] * (c[1] + x * (2 * c[2] + x * (3 * c[3] + x * 4 * c[4])))
        return self._state(np.zeros(3, np.int64), 0.0)

    def _state(self, hits, t) -> MujocoState:
        d = self.data
        physics = np.empty(mujoco.mj_stateSize(self.model, SPEC))
        mujoco.mj_getState(self.model, d, physics, SPEC)
        return MujocoState(q=d.qpos[self._qadr].copy(), qd=d.qvel[self._dadr].copy(), t=t,
                           endstop_hits=hits, physics=physics, model=self.model)

    def measured(self, state: MujocoState):
        """Exact: encoder noise is native only (sim_schema.NATIVE_ONLY)."""
        return state.q, state.qd

    def step(self, state: MujocoState, tau_cmd, dt: float):
        """One control period dt with the saturated effort held; (new state, applied effort).

        A step MuJoCo finds unstable (it would reset its data) gives a non-finite state, which
        the simulator refuses as outside its faithful range.
        """
        m, d, cfg = self.model, self.data, self.config
        if state.model is not m:  # a state of the model before a rebuild (a live change)
            state = replace(self.initial(state.q, state.qd), t=state.t,
                            endstop_hits=state.endstop_hits)
        tau = plant.saturate(tau_cmd, cfg.effort_limit)
        mujoco.mj_setState(m, d, state.physics, SPEC)
        d.time = state.t
        for j, act, gear in self._motors:
            d.ctrl[act] = tau[j] / gear
        d.qfrc_applied[:] = 0.0
        for w in _UNSTABLE:
            d.warning[w].number = 0
        h = dt / self.substeps
        hits = np.array(state.endstop_hits, dtype=np.int64)
        qpos = d.qpos
        last = [float(x) for x in state.q]
        for i in range(self.substeps):
            if not cfg.disturbance_free:
                d.qfrc_applied[self._dadr] = cfg.disturbance(state.t + i * h)
            mujoco.mj_step(m, d)
            for j, adr, lo, hi in self._limited:  # plain floats: this runs every MuJoCo step
                x = float(qpos[adr])
                if (x >= hi and last[j] < hi) or (x <= lo and last[j] > lo):
                    hits[j] += 1
                last[j] = x
        new_state = self._state(hits, state.t + dt)
        if any(d.warning[w].number for w in _UNSTABLE):  # MuJoCo reset its data
            new_state = replace(new_state, q=np.full(3, math.nan), qd=np.full(3, math.nan))
        return new_state, d.qfrc_actuator[self._dadr].copy()
