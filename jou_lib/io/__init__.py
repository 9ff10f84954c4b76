"""Files in and out: ROS bags (:mod:`.bags`, the only package that imports rosbags), jou's own files
(:mod:`.formats`: LEGS.csv, STATS.csv, MODEL.yaml, TUM, ROS parameters), baglists (:mod:`.baglist`,
thesis §5.4.3) and setup files (:mod:`.setup`, SPEC §5). May use the models to read and write them;
never imports the pipeline, the studies or plotting.
"""
