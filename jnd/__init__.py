"""Just Noticeable Distortion profile for flat-shaded meshes (Nader et al., IEEE TVCG 2016)."""
