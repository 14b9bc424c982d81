"""The GERMS-like simulator: its parameters and presets (`config`), what it draws before any
pixel (`tracks`), the described scene (`scene`), `meshes`, `quaternions`, the `renderer`, and
writing a store (`simulate`, `daor data sim`); `toy`, a tiny synthetic store made in
milliseconds for tests. pybullet is imported only where a scene is rendered."""
