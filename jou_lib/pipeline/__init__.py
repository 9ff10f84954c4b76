"""What a user runs, in order: a recording's reference and clock (:mod:`.clock`, :mod:`.body_offset`),
legs (:mod:`.legs`, :mod:`.pose_tracks`), groups and their statistics (:mod:`.groups`), the model
applied to a bag (:mod:`.apply`, :mod:`.annotate`), trajectories as TUM files (:mod:`.trajectories`),
experiment 2's Vive errors (:mod:`.vive`), and several sessions of (setup, bags) pooled (:mod:`.sessions`). Built on :mod:`jou_lib.io` and :mod:`jou_lib.models`;
never imports the studies or plotting.
"""
