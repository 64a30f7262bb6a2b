"""FLAME: the head model file, its channel layout, fitting vertices to it, driving a FLAME head."""
