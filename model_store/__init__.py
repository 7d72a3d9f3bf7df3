"""The versioned model store, the only contract between training and serving — not
built yet: see issue 3. Until then ``gnet train`` writes a checkpoint folder
(``model.safetensors`` + ``model.json``) inside its report folder.
"""
