"""Blender adapters: read an armature's motion into arrays, write arrays back as a new action.

Everything here runs on Blender's main thread. The arrays these modules produce and consume
are plain numpy, so the editing engine and the pose fit (``refit_addon.core``) never see bpy.
"""
