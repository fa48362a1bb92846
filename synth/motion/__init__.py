"""The motion library: two-person scenes (boxing, dance, crossing), the pose composer
(FK trunk + IK limbs + footstep planner), BVH import/export and retargeting."""
