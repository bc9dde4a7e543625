"""The additive side: orientation, footprints, collision regions, strategy, layout."""
