"""Camera-like worlds: rooms, an apartment, a corridor and a hall built from photographs and procedural
materials, rendered by pyrender (OpenGL, headless through EGL) through a camera model with lens
distortion, auto-exposure, sensor noise and motion blur (docs/worlds.md)."""
