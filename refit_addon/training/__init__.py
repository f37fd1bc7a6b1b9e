"""Training data and training for ReFit's editing model (never imports bpy).

Data flows one way: ``scripts/prepare_data.py`` turns the shared mocap into one cache
(``motion_cache``: every clip on the ReFit body at 10 fps, style-pair alignments, donor and
kick windows), and ``sampler.WindowSampler`` turns the cache into training batches, building
the three tasks' triplets online (``cutmix``, ``adjustments``, style pairs) on top of ``body``.
"""
