<?xml version="1.0" encoding="utf-8"?>
<!-- The bundled Cornell box (scene.json and its world-space OBJ files) as a Mitsuba 3 scene.
     jaxpt: jaxpt.formats.mitsuba_xml.load_mitsuba_xml("data/cornell/cornell.xml")
     Mitsuba 3: mitsuba data/cornell/cornell.xml -D spp=1024 -->
<scene version="3.0.0">
    <default name="spp" value="64"/>

    <integrator type="path">
        <integer name="max_depth" value="-1"/>
        <integer name="rr_depth" value="5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3.9" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="64"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
    </bsdf>
    <bsdf type="diffuse" id="green">
        <rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/>
    </bsdf>
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/>
    </bsdf>

    <!-- The meshes are in world space and shaded with face normals (as jaxpt does). -->
    <shape type="obj">
        <string name="filename" value="light.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
        <emitter type="area">
            <rgb name="radiance" value="18.387, 13.9873, 6.75357"/>
        </emitter>
    </shape>
    <shape type="obj">
        <string name="filename" value="floor.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="ceiling.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="back.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="green-wall.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="green"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="red-wall.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="red"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="small-box.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="large-box.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
</scene>
