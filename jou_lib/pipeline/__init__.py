"""What a user runs, in order (docs/PIPELINE.md draws the flow): the stages of a leg's life —
:mod:`.inputs` (baglists, bags, folders), :mod:`.recording` (a bag's streams, read and cleaned),
:mod:`.alignment` (the clock, :mod:`.clock`, and the body in base_link, :mod:`.body_offset`),
:mod:`.track` (the reference on the odometry's clock), :mod:`.legs` (cut, with their errors),
:mod:`.extract` (every bag into one table, in the worker processes of :mod:`.batch`) — then groups
and their statistics (:mod:`.groups`). Built on them: the legs of a calibration
(:mod:`.calibration_legs`), checkpoints along legs (:mod:`.pose_tracks`), the model applied to a bag
(:mod:`.apply`, :mod:`.annotate`), trajectories as TUM files (:mod:`.trajectories`), experiment 2's Vive
errors (:mod:`.vive`), and several sessions of (setup, bags) pooled (:mod:`.sessions`). Built on
:mod:`jou_lib.io` and :mod:`jou_lib.models`; never imports the studies or plotting.
"""
