# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion: MMD motion files and poses (first stage of the data flow).

Takes in: VMD files (``vmd_file``, ``vmd_layout``), BVH motion captures (``bvh``,
``bone_map``, ``bvh_retarget``), and dances as poses to write out.
Gives out: a motion's 79-d poses and joint positions at any frame (``bake`` on the MMD
``source_rig``, with MMD's ``ik``; ``curves`` plays MMD's interpolation), the standard
``skeleton`` and pose layout, ``quat`` and ``retarget`` math, and a dance's poses back as
VMD bone tracks with sparse bezier keys (``dance_keys`` over ``keyreduce``,
``keysegments``, ``keyfit``).
"""
