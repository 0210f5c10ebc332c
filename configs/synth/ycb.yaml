# YCB objects of seed 001 (Mak's thesis), as a small diff over YcbConfig's defaults.
#
#   clutterkit synth ycb --out D --config configs/synth/ycb.yaml --num 1600
#
# The thesis's domain-randomised training set (§3.1.2): one object per image, 100 images
# per object of Table 4.1 (so --num 1600), over a texture from the 252-texture bank.
# Variants, as --set diffs on top of this file:
#   standard (plain) set:      --set background=plain
#   test scenarios (§4.4):     --set scenes=isolated | packed | piled | cluttered
#   real YCB meshes:           --set objects.root=/path/to/ycb_objects
#       PyBullet layout (YcbBanana/model.urdf: mass, friction, V-HACD collision, visual mesh
#       and texture; e.g. pybullet-object-models/pybullet_object_models/ycb_objects) or the
#       official layout (011_banana/google_16k/textured.obj); per object the visual mesh falls
#       back to the collision mesh and the texture to a flat colour (dataset.json `objects`
#       and the card say which).
#   your own textures:         --set textures.root=/path/to/vistex
#   448×448 model input crop:  --set camera.width=448 --set camera.height=448
scenes: single
background: textured
per_object: 100
