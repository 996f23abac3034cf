"""ANDES, the open power-system dynamics simulator, behind the benchmark's controllers.
"""
