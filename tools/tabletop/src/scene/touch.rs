//! What the gripper does to what it does not hold: grasps (or squeezes out) the free object,
//! pushes, tips or twists it, and touches the fixtures and the table.

use super::super::contact::{self, Body, object_centre, penetrates, probe_pads, relative};
use super::{Held, Scene, StepEvents};
use nalgebra::Vector3;
use shm_types::pose::Pose;

impl Scene {
    pub(super) fn try_grasp(&mut self, ev: &mut StepEvents) {
        let c = probe_pads(&self.gripper, &self.tcp, &self.object);
        let Some(w) = c.width() else { return };
        if self.width > w + 0.0005 {
            return; // pads have not reached the object yet
        }
        match contact::judge_grasp(&self.tcp, &self.object, &c) {
            Ok(()) => {
                self.object.pose = contact::centre_in_grasp(&self.tcp, &self.object, &c);
                let rel = relative(&self.tcp, &self.object.pose);
                self.held = Some(Held {
                    rel,
                    width: w,
                    slip: 0.0,
                });
                self.width = w;
                self.events.grasps += 1;
                ev.grasped = true;
            }
            Err(f) => {
                // A failed grasp squeezes the object out sideways along the pads.
                let y = self.tcp.rotation * Vector3::y();
                let mut dir = Vector3::new(y.x, y.y, 0.0) * c.centre_tcp.y.signum();
                if dir.norm() < 1e-9 {
                    dir = Vector3::x();
                }
                let dir = dir.normalize();
                for (k, (shape, pose)) in self
                    .gripper
                    .solids(&self.tcp, self.width)
                    .into_iter()
                    .enumerate()
                {
                    let samples = if k == 2 {
                        &self.palm_samples
                    } else {
                        &self.finger_samples
                    };
                    let solid = Body { shape, pose };
                    contact::push_out(
                        &mut self.object,
                        &self.object_samples,
                        &solid,
                        samples,
                        &dir,
                    );
                }
                self.events.failed_grasps += 1;
                self.events.last_grasp_failure = Some(f);
                ev.grasp_failed = Some(f);
            }
        }
    }

    pub(super) fn push_by_gripper(
        &mut self,
        prev_tcp: &Pose,
        prev_width: f64,
        dt: f64,
        ev: &mut StepEvents,
    ) {
        let reach = self.object.shape.bounding_radius() + self.gripper.finger_length + 0.1;
        if (object_centre(&self.object) - self.tcp.position).norm() > reach {
            self.touching = false;
            return;
        }
        let now = self.gripper.solids(&self.tcp, self.width);
        let before = self.gripper.solids(prev_tcp, prev_width);
        let mut touching = false;
        for (k, (shape, pose)) in now.into_iter().enumerate() {
            let samples = if k == 2 {
                &self.palm_samples
            } else {
                &self.finger_samples
            };
            let solid = Body { shape, pose };
            if !penetrates(&self.object, &self.object_samples, &solid, samples) {
                continue;
            }
            let moved = pose.position - before[k].1.position;
            let mut dir = Vector3::new(moved.x, moved.y, 0.0);
            let from_above = dir.norm() < 1e-4;
            if from_above {
                let c = object_centre(&self.object) - pose.position;
                dir = Vector3::new(c.x, c.y, 0.0);
            }
            if dir.norm() < 1e-9 {
                dir = Vector3::x();
            }
            let dir = dir.normalize();
            let o = &self.object;
            let upright = contact::axis(o).z > 0.9;
            let tall = o.shape.height() > contact::TIP_RATIO * contact::width(&o.shape);
            let contact_height = self.tcp.position.z.max(0.0) - o.pose.position.z;
            let hand = self.tcp.position - prev_tcp.position;
            let hand_moving = hand.x.hypot(hand.y) > contact::TIP_SPEED * dt;
            if upright
                && tall
                && (hand_moving || from_above)
                && contact_height > o.shape.height() / 2.0
            {
                contact::tip_over(&mut self.object, &dir);
                self.events.tipped = true;
            } else if from_above && !self.touching {
                // Coming down on it: the object squirts out from under the solid and twists.
                let lever = (object_centre(&self.object) - pose.position).cross(&dir).z;
                contact::twist(
                    &mut self.object,
                    contact::KNOCK_TWIST * if lever < 0.0 { -1.0 } else { 1.0 },
                );
            }
            touching = true;
            contact::push_out(
                &mut self.object,
                &self.object_samples,
                &solid,
                samples,
                &dir,
            );
            self.events.knock_steps += 1;
            ev.knocked = true;
        }
        self.touching = touching;
    }

    pub(super) fn touch_fixtures_and_table(&mut self) {
        if self.tcp.position.z < 0.0 {
            self.events.table_steps += 1;
        }
        let solids = self.gripper.solids(&self.tcp, self.width);
        let tcp = self.tcp.position;
        let hit = self.fixed.iter().any(|(f, fs)| {
            let reach = f.shape.bounding_radius() + self.gripper.finger_length + 0.1;
            if (object_centre(f) - tcp).norm() > reach {
                return false;
            }
            solids.iter().enumerate().any(|(k, (shape, pose))| {
                let samples = if k == 2 {
                    &self.palm_samples
                } else {
                    &self.finger_samples
                };
                penetrates(
                    &Body {
                        shape: *shape,
                        pose: *pose,
                    },
                    samples,
                    f,
                    fs,
                )
            })
        });
        if hit {
            self.events.fixture_steps += 1;
        }
    }
}
