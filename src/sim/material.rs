//! Surface materials: reflectance, extra dropout and porosity.

/// What a surface is made of; drives intensity, dropout and see-through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Road surface.
    Asphalt,
    /// Sidewalk, building walls.
    Concrete,
    /// Poles, metal parts.
    Metal,
    /// Vehicle body paint with a per-vehicle reflectance in [0, 1].
    Paint(f64),
    /// Vehicle windows: dark and often lost.
    Glass,
    /// Tyres.
    Rubber,
    /// Tree crowns and bushes: partly see-through.
    Foliage,
    /// Tree trunks.
    Bark,
    /// People: clothes and skin.
    Cloth,
}

impl Material {
    /// Diffuse reflectance in [0, 1].
    pub fn reflectance(self) -> f64 {
        match self {
            Material::Asphalt => 0.08,
            Material::Concrete => 0.25,
            Material::Metal => 0.55,
            Material::Paint(r) => r,
            Material::Glass => 0.05,
            Material::Rubber => 0.04,
            Material::Foliage => 0.35,
            Material::Bark => 0.2,
            Material::Cloth => 0.3,
        }
    }

    /// Extra probability that a return from this material is lost.
    pub fn extra_dropout(self) -> f64 {
        match self {
            Material::Glass => 0.6,
            Material::Rubber => 0.2,
            _ => 0.0,
        }
    }

    /// Probability that a ray passes through the surface (gaps between leaves).
    pub fn transmittance(self) -> f64 {
        match self {
            Material::Foliage => 0.45,
            _ => 0.0,
        }
    }
}
