"""Analyses of a store without a trained model: how informative each view is
(`informativeness`), what more views add (`fusion_gain`), the thumbnail nearest-neighbour
classifier both use (`nearest_neighbour`), and a contact sheet (`sheet`)."""
